/* wrenchtab.h - real-time decoupling for a Lorentz-force maglev planar motor from a wrench
 * lookup table exported by `wrenchtab export --target c`.
 *
 * C99, libc and libm only. wt_load allocates the table (and its disabled-coil mask) once;
 * wt_decouple allocates nothing, keeps no state between calls and may run concurrently on one
 * table from several threads (wt_set_coil_disabled changes the table: call it between cycles).
 *
 * Units: pose (x, y, z) in m and (roll, pitch, yaw) in rad, R = Rx(roll) Ry(pitch) Rz(yaw),
 * origin at the centre of the stator's coil array on the coils' top surface, z up.
 * K rows are (Fx, Fy, Fz) in N/A and (Tx, Ty, Tz) in N m/A (torque about the mover origin).
 */
#ifndef WRENCHTAB_H
#define WRENCHTAB_H

#include <stddef.h>

#include "wt_status.h" /* WT_OK and the statuses shared with the Python runtime (generated) */

#ifdef __cplusplus
extern "C" {
#endif

/* The precision of the arithmetic and of the arrays wt_decouple fills: double, or float when
 * compiled with -DWT_SINGLE (the single-precision build, for a single-precision FPU; it reads
 * float32 tables only: `wrenchtab export --dtype float32`). Compile the caller with the same flag. */
#ifdef WT_SINGLE
typedef float wt_real;
#else
typedef double wt_real;
#endif

#define WT_FORMAT_VERSION 5
#define WT_MAX_COILS 64         /* active coils per decoupling: arrays up to 8 x 8 */
#define WT_MAX_CORNERS 1024     /* interpolation corners (product of the axes' taps) */

/* load and argument errors (the decoupling statuses are in wt_status.h) */
enum {
    WT_ERR_ARGUMENT = 20,       /* a NULL pointer or a bad flag */
    WT_ERR_IO = 21,             /* the file cannot be opened or read */
    WT_ERR_MAGIC = 22,          /* not a wrenchtab table */
    WT_ERR_VERSION = 23,        /* a format version this code does not read */
    WT_ERR_TRUNCATED = 24,      /* shorter than its header says */
    WT_ERR_CHECKSUM = 25,       /* CRC-32 mismatch: corrupt data */
    WT_ERR_FORMAT = 26,         /* inconsistent header or parameters */
    WT_ERR_UNSUPPORTED = 27,    /* a big-endian host, more than WT_MAX_COILS coils or WT_MAX_CORNERS corners */
    WT_ERR_NOMEM = 28           /* out of memory while loading */
};

/* flags for wt_decouple_ex */
#define WT_CLAMP 1u  /* clamp x, y, z, roll and pitch into the table instead of failing */
/* or-ed into WT_OK by wt_decouple_ex with WT_CLAMP when the clamp moved the pose into the table:
   K is then that of the nearest pose the table covers, not of the pose asked for */
#define WT_CLAMPED 0x100

typedef struct wt_table wt_table;

/* Load and verify a table file (magic, version, sizes, CRC-32, parameters). On success *table
 * owns its memory; free it with wt_free. */
int wt_load(const char *path, wt_table **table);

/* The same from a table image in memory (e.g. compiled in with `--embed`); the bytes are
 * copied, so `data` may be freed or be read-only afterwards. */
int wt_load_memory(const void *data, size_t size, wt_table **table);

/* Paper Section 4.4, Steps 1-4: the nearest n x n active array, the exact first-quadrant pose,
 * interpolation, rows and columns back, K+ = K^T (K K^T)^-1 on the controlled rows.
 * With n = wt_n_coils(t): coils[n] receives the stator indices of the active coils (row-major
 * from the largest y, column 0 at the smallest x) in the order of K's columns; K[6 * n] is K
 * row-major 6 x n; K_pinv[n * 6] is K+ row-major n x 6 with zero columns for uncontrolled rows
 * (Tz for a 5-DOF mover). Arrays of WT_MAX_COILS coils fit every table.
 * Returns WT_OK or a status; on error the outputs are unspecified. With WT_CLAMP (wt_decouple_ex),
 * WT_OK | WT_CLAMPED when the pose was clamped into the table. A table of float64 values loaded by
 * the single-precision build is WT_ERR_UNSUPPORTED. */
int wt_decouple(const wt_table *t, const wt_real pose[6], int *coils, wt_real *K, wt_real *K_pinv);

/* wt_decouple with flags (WT_CLAMP). */
int wt_decouple_ex(const wt_table *t, const wt_real pose[6], unsigned flags, int *coils, wt_real *K,
                   wt_real *K_pinv);

const char *wt_strerror(int status);
void wt_free(wt_table *t);

/* What the table holds. */
int wt_n_coils(const wt_table *t);          /* n, active coils per decoupling */
int wt_array_size(const wt_table *t);       /* side of the active array (n = side^2) */
int wt_n_controlled(const wt_table *t);     /* controlled rows: 5 or 6 */
int wt_controlled_row(const wt_table *t, int j);  /* 0..5 = Fx, Fy, Fz, Tx, Ty, Tz */
int wt_n_axes(const wt_table *t);           /* 5 (no yaw axis) or 6 */
/* axis a = 0..5 (x, y, z, roll, pitch, yaw): first value, step, number of values (m, rad) */
int wt_axis(const wt_table *t, int a, double *start, double *step, int *count);
int wt_axis_order(const wt_table *t, int a); /* interpolation order: 1 linear, 3 cubic; -1 bad a */
double wt_yaw_period(const wt_table *t);    /* the mover's yaw period (rad); 0 when it has no yaw axis */

/* A failed coil: drop stator coil `coil` (disabled = 1) from every following decoupling, or take
 * it back (0). Its column of K is then zero and K+ spreads the wrench over the other active coils
 * (as the Python runtime's Table.set_disabled_coils). A pose where the remaining coils cannot
 * produce every controlled row returns WT_ERR_SINGULAR. Returns WT_OK or WT_ERR_ARGUMENT. */
int wt_set_coil_disabled(wt_table *t, int coil, int disabled);
int wt_coil_disabled(const wt_table *t, int coil);  /* 1 when disabled */
/* A coil's gain, the current it carries per ampere commanded (a calibrated stator; default 1):
   K's column is scaled by it, so K+ gives amplifier commands. gain > 0; call between cycles. */
int wt_set_coil_gain(wt_table *t, int coil, double gain);
double wt_coil_gain(const wt_table *t, int coil);  /* 0 for a coil outside the stator */
int wt_n_stator_coils(const wt_table *t);           /* coils of the stator (valid indices 0 .. n - 1) */

/* Several movers on one stator, all decoupled by table t (wrenchtab.Fleet with one table; the
 * same bits in double precision). wt_fleet_new: n_movers (1 .. WT_MAX_MOVERS) movers whose magnet
 * footprint is the box bounds = {x_min, x_max, y_min, y_max} (m, mover frame; wrenchtab's
 * Mover.xy_bounds) and that must stay clearance (m) apart edge to edge; it allocates the fleet's
 * scratch once (free it with wt_fleet_free; t must outlive it). A coil table whose x, y range reaches
 * beyond its activation square gives each mover its columns of the other movers' coils within that
 * range too (wrenchtab.Table.reach), which joins their groups.
 * wt_fleet_decouple: poses[6 * n_movers]; with n = wt_n_coils(t) and M = n_movers * n it writes
 * *m (columns used), coils[M] (the union's stator indices, group by group), K[6 n_movers * M]
 * (row-major, row stride M: mover k's wrench in rows 6k .. 6k+5), K_pinv[M * 6 n_movers] (row-major,
 * row stride 6 n_movers: the joint minimum-norm inverse, zero columns for uncontrolled rows) and
 * groups[n_movers] (each mover's group: its smallest mover). Returns WT_OK, WT_ERR_OVERLAP or
 * WT_ERR_CLEARANCE (movers *which and a later one), a mover's decoupling status (mover *which), or
 * WT_ERR_SINGULAR (a joint group's rows are dependent). */
#define WT_MAX_MOVERS 16
typedef struct wt_fleet wt_fleet;
int wt_fleet_new(const wt_table *t, int n_movers, const double bounds[4], double clearance, wt_fleet **fleet);
int wt_fleet_decouple(wt_fleet *f, const wt_real *poses, unsigned flags, int *m, int *coils, wt_real *K,
                      wt_real *K_pinv, int *groups, int *which);
void wt_fleet_free(wt_fleet *f);

#ifdef __cplusplus
}
#endif
#endif
