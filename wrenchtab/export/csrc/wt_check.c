/* wt_check: runs the exported decoupler for wrenchtab's tests and benchmarks.
 *
 *   wt_check load TABLE            print the load status code and message
 *   wt_check loadmem TABLE         the same through wt_load_memory
 *   wt_check run TABLE POSES OUT CLAMP [DISABLED [GAINS]]
 *        POSES: float64 (P, 6); OUT: per pose int32 status, int32 coils[n],
 *        float64 K[6 * n], float64 K_pinv[n * 6] (packed, little-endian), n = wt_n_coils (also
 *        from the single-precision build, -DWT_SINGLE: its float results widened);
 *        DISABLED: comma-separated stator coils to disable first; GAINS: coil:gain,... to set first
 *   wt_check fleet TABLE POSES OUT CLAMP NMOVERS XMIN,XMAX,YMIN,YMAX CLEARANCE
 *        POSES: float64 (P, NMOVERS, 6); OUT per case: int32 status, which, m, coils[M], groups[N],
 *        float64 K[6 N * M], K_pinv[M * 6 N] (M = N * wt_n_coils)
 *   wt_check bench TABLE POSES OUT REPEAT
 *        OUT: float64 nanoseconds per call, P * REPEAT values (in pose order, repeated)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "wrenchtab.h"

static double *read_poses(const char *path, long *n)
{
    FILE *f = fopen(path, "rb");
    long bytes;
    double *p;
    if (f == NULL)
        return NULL;
    fseek(f, 0, SEEK_END);
    bytes = ftell(f);
    fseek(f, 0, SEEK_SET);
    *n = bytes / (long)(6 * sizeof(double));
    p = (double *)malloc((size_t)(*n > 0 ? *n : 1) * 6 * sizeof(double));
    if (p == NULL || fread(p, 6 * sizeof(double), (size_t)*n, f) != (size_t)*n) {
        fclose(f);
        free(p);
        return NULL;
    }
    fclose(f);
    return p;
}

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    wt_table *t = NULL;
    int st, nc, coils[WT_MAX_COILS];
    wt_real K[6 * WT_MAX_COILS], Kp[6 * WT_MAX_COILS], pose[6];
    double Kd[6 * WT_MAX_COILS], Kpd[6 * WT_MAX_COILS];
    long n, i, r, repeat;
    int j;
    double *poses;
    wt_real *rposes;
    FILE *out;
    if (argc >= 3 && strcmp(argv[1], "loadmem") == 0) {
        FILE *f = fopen(argv[2], "rb");
        long bytes;
        unsigned char *data;
        if (f == NULL)
            return 2;
        fseek(f, 0, SEEK_END);
        bytes = ftell(f);
        fseek(f, 0, SEEK_SET);
        data = (unsigned char *)malloc((size_t)bytes + 1);
        if (data == NULL || fread(data, 1, (size_t)bytes, f) != (size_t)bytes)
            return 2;
        fclose(f);
        st = wt_load_memory(data, (size_t)bytes, &t);
        free(data);
        printf("%d %s\n", st, wt_strerror(st));
        wt_free(t);
        return 0;
    }
    if (argc < 3)
        return 2;
    st = wt_load(argv[2], &t);
    if (strcmp(argv[1], "load") == 0) {
        printf("%d %s\n", st, wt_strerror(st));
        if (st == WT_OK)
            printf("coils %d rows %d axes %d yaw_period %.17g\n", wt_n_coils(t), wt_n_controlled(t),
                   wt_n_axes(t), wt_yaw_period(t));
        wt_free(t);
        return 0;
    }
    if (st != WT_OK || argc < 6) {
        fprintf(stderr, "%s\n", wt_strerror(st));
        return 2;
    }
    poses = read_poses(argv[3], &n);
    out = fopen(argv[4], "wb");
    if (poses == NULL || out == NULL)
        return 2;
    nc = wt_n_coils(t);
    rposes = (wt_real *)malloc((size_t)(n > 0 ? n : 1) * 6 * sizeof(wt_real));
    if (rposes == NULL)
        return 2;
    for (i = 0; i < 6 * n; i++) /* the decoupler's precision (float in the single-precision build) */
        rposes[i] = (wt_real)poses[i];
    if (strcmp(argv[1], "run") == 0) {
        unsigned flags = atoi(argv[5]) ? WT_CLAMP : 0u;
        if (argc >= 7 && argv[6][0] != '\0') {
            char *p = argv[6];
            while (*p) {
                char *end;
                long c = strtol(p, &end, 10);
                if (end == p || wt_set_coil_disabled(t, (int)c, 1) != WT_OK)
                    return 2;
                p = *end == ',' ? end + 1 : end;
            }
        }
        if (argc >= 8 && argv[7][0] != '\0') {
            char *p = argv[7];
            while (*p) {
                char *end, *end2;
                long c = strtol(p, &end, 10);
                double g;
                if (end == p || *end != ':')
                    return 2;
                g = strtod(end + 1, &end2);
                if (end2 == end + 1 || wt_set_coil_gain(t, (int)c, g) != WT_OK)
                    return 2;
                p = *end2 == ',' ? end2 + 1 : end2;
            }
        }
        for (i = 0; i < n; i++) {
            int s32;
            memset(coils, 0, sizeof coils);
            memset(K, 0, sizeof K);
            memset(Kp, 0, sizeof Kp);
            s32 = wt_decouple_ex(t, rposes + 6 * i, flags, coils, K, Kp);
            for (j = 0; j < 6 * nc; j++) { /* float64 out, whatever the build's precision */
                Kd[j] = (double)K[j];
                Kpd[j] = (double)Kp[j];
            }
            fwrite(&s32, sizeof s32, 1, out);
            fwrite(coils, sizeof coils[0], (size_t)nc, out);
            fwrite(Kd, sizeof Kd[0], (size_t)(6 * nc), out);
            fwrite(Kpd, sizeof Kpd[0], (size_t)(6 * nc), out);
        }
    } else if (strcmp(argv[1], "fleet") == 0 && argc >= 9) {
        unsigned flags = atoi(argv[5]) ? WT_CLAMP : 0u;
        int N = atoi(argv[6]), M, m, which, *fc, *groups;
        double bounds[4];
        wt_real *fK, *fKp;
        wt_fleet *fl = NULL;
        if (sscanf(argv[7], "%lf,%lf,%lf,%lf", &bounds[0], &bounds[1], &bounds[2], &bounds[3]) != 4 ||
            wt_fleet_new(t, N, bounds, atof(argv[8]), &fl) != WT_OK)
            return 2;
        M = N * nc;
        fc = (int *)malloc((size_t)M * sizeof(int));
        groups = (int *)malloc((size_t)N * sizeof(int));
        fK = (wt_real *)malloc((size_t)(6 * N * M) * sizeof(wt_real));
        fKp = (wt_real *)malloc((size_t)(6 * N * M) * sizeof(wt_real));
        if (!fc || !groups || !fK || !fKp)
            return 2;
        for (i = 0; i + N <= n; i += N) {
            int s32, q;
            m = 0;
            which = -1;
            memset(fc, 0, (size_t)M * sizeof(int));
            memset(groups, 0, (size_t)N * sizeof(int));
            memset(fK, 0, (size_t)(6 * N * M) * sizeof(wt_real));
            memset(fKp, 0, (size_t)(6 * N * M) * sizeof(wt_real));
            s32 = wt_fleet_decouple(fl, rposes + 6 * i, flags, &m, fc, fK, fKp, groups, &which);
            fwrite(&s32, sizeof s32, 1, out);
            fwrite(&which, sizeof which, 1, out);
            fwrite(&m, sizeof m, 1, out);
            fwrite(fc, sizeof fc[0], (size_t)M, out);
            fwrite(groups, sizeof groups[0], (size_t)N, out);
            for (q = 0; q < 6 * N * M; q++) {
                double v = (double)fK[q];
                fwrite(&v, sizeof v, 1, out);
            }
            for (q = 0; q < 6 * N * M; q++) {
                double v = (double)fKp[q];
                fwrite(&v, sizeof v, 1, out);
            }
        }
        free(fc);
        free(groups);
        free(fK);
        free(fKp);
        wt_fleet_free(fl);
    } else if (strcmp(argv[1], "bench") == 0) {
        double *ns, t0;
        repeat = atol(argv[5]);
        ns = (double *)malloc((size_t)(n * repeat > 0 ? n * repeat : 1) * sizeof(double));
        if (ns == NULL)
            return 2;
        for (i = 0; i < n && i < 1000; i++) /* warm the caches and the branch predictors */
            wt_decouple(t, rposes + 6 * i, coils, K, Kp);
        for (r = 0; r < repeat; r++) {
            for (i = 0; i < n; i++) {
                for (j = 0; j < 6; j++) /* outside the clock, as a controller's pose arrives */
                    pose[j] = rposes[6 * i + j];
                t0 = now_ns();
                wt_decouple(t, pose, coils, K, Kp);
                ns[r * n + i] = now_ns() - t0;
            }
        }
        fwrite(ns, sizeof(double), (size_t)(n * repeat), out);
        free(ns);
    }
    fclose(out);
    free(rposes);
    free(poses);
    wt_free(t);
    return 0;
}
