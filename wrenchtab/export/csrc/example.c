/* example.c - load the exported table, decouple one pose, print the active coils, K and the
 * currents for a lift of 1 N. Build and run with `make`.
 *
 * With -DWT_EMBED the table comes from wrenchtab_table_data.h (`wrenchtab export --embed`)
 * instead of a file. */
#include <stdio.h>
#include <stdlib.h>

#include "wrenchtab.h"
#ifdef WT_EMBED
#include "wrenchtab_table_data.h"
#endif

int main(int argc, char **argv)
{
    wt_table *t = NULL;
    int coils[WT_MAX_COILS], status, i, j, n;
    wt_real K[6 * WT_MAX_COILS], K_pinv[WT_MAX_COILS * 6];
    double z0, dz, current;
    static const char *rows[6] = {"Fx N/A", "Fy N/A", "Fz N/A", "Tx Nm/A", "Ty Nm/A", "Tz Nm/A"};
    wt_real pose[6] = {0.010, 0.005, 0.0, 0.02, -0.01, 0.3}; /* m, m, m, rad, rad, rad */
    int zcount;

#ifdef WT_EMBED
    (void)argc;
    (void)argv;
    status = wt_load_memory(wt_table_data, WT_TABLE_DATA_SIZE, &t);
#else
    status = wt_load(argc > 1 ? argv[1] : "wrenchtab_table.bin", &t);
#endif
    if (status != WT_OK) {
        fprintf(stderr, "wt_load: %s\n", wt_strerror(status));
        return 1;
    }
    wt_axis(t, 2, &z0, &dz, &zcount);
    pose[2] = (wt_real)(z0 + 0.5 * dz * (zcount - 1)); /* mid height of the table */
    n = wt_n_coils(t);
    printf("table: %d active coils, %d controlled rows, %d axes\n", n, wt_n_controlled(t), wt_n_axes(t));
    printf("pose: x %.4f m, y %.4f m, z %.4f m, roll %.3f, pitch %.3f, yaw %.3f rad\n",
           (double)pose[0], (double)pose[1], (double)pose[2], (double)pose[3], (double)pose[4], (double)pose[5]);

    status = wt_decouple(t, pose, coils, K, K_pinv);
    if (status != WT_OK) {
        fprintf(stderr, "wt_decouple: %s\n", wt_strerror(status));
        wt_free(t);
        return 1;
    }
    printf("active coils:");
    for (j = 0; j < n; j++)
        printf(" %d", coils[j]);
    printf("\nK (columns in the order above):\n");
    for (i = 0; i < 6; i++) {
        printf("  %-8s", rows[i]);
        for (j = 0; j < n; j++)
            printf(" %8.4f", (double)K[i * n + j]);
        printf("\n");
    }
    /* currents = K+ w for w = (0, 0, 1 N, 0, 0, 0): the Fz column of K+ */
    printf("currents for Fz = 1 N (A):");
    for (j = 0; j < n; j++) {
        current = K_pinv[j * 6 + 2];
        printf(" %.3f", current);
    }
    printf("\n");

    pose[2] = 1.0; /* far above the table: a status, not a number */
    status = wt_decouple(t, pose, coils, K, K_pinv);
    printf("at z = 1 m: status %d (%s)\n", status, wt_strerror(status));
    wt_free(t);
    return 0;
}
