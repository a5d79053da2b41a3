/* wrenchtab.c - see wrenchtab.h. The four steps mirror the Python runtime
 * (wrenchtab/runtime/kernels/lookup.py and the kernels it calls) operation for operation; the offsets
 * of the binary's parameters come from wt_layout.h, generated from wrenchtab/runtime/kernels/layout.py
 * by the exporter. */
#if defined(__linux__) && !defined(WT_NO_HUGE_PAGES) && !defined(_GNU_SOURCE)
#define _GNU_SOURCE /* madvise and posix_memalign: the table on 2 MiB pages (alloc_table) */
#endif
#include "wrenchtab.h"
#include "wt_layout.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#if defined(__linux__) && !defined(WT_NO_HUGE_PAGES)
#include <sys/mman.h>
#define WT_HUGE_PAGES 1
#endif

#define HEADER_BYTES 48u

/* the arithmetic's precision: double, or float in the single-precision build (-DWT_SINGLE) */
#ifdef WT_SINGLE
#define WT_C(x) x##f
#define wt_sqrt sqrtf
#define wt_fabs fabsf
#define wt_atan2 atan2f
#define wt_asin asinf
#define wt_fmod fmodf
#define wt_floor floorf
#define wt_ceil ceilf
#define wt_sin sinf
#define wt_cos cosf
#define WT_ON_NODE WT_C(1e-6)    /* |v - v0| of a single-node axis (m or rad) */
#define WT_TOL_MIN WT_C(1e-4)    /* least grid tolerance (cells): float rounding of (v - v0) / step */
#define WT_PIVOT WT_C(1e-6)      /* least Cholesky pivot of the unit-diagonal Gram matrix */
#define WT_FLEET_PIVOT WT_C(1e-6) /* least Cholesky pivot (relative) of a fleet group's Gram matrix */
#else
#define WT_C(x) x
#define wt_sqrt sqrt
#define wt_fabs fabs
#define wt_atan2 atan2
#define wt_asin asin
#define wt_fmod fmod
#define wt_floor floor
#define wt_ceil ceil
#define wt_sin sin
#define wt_cos cos
#define WT_ON_NODE 1e-12
#define WT_PIVOT PIVOT_RTOL
#define WT_FLEET_PIVOT FLEET_PIVOT_RTOL
#endif

struct wt_table {
    const int32_t *ip;
    const wt_real *fp;   /* the float parameters (in the single-precision build a float copy, fp_own) */
    wt_real *fp_own;
    const double *k64;   /* K coefficients when stored as float64, else NULL */
    const float *k32;    /* K coefficients when stored as float32, else NULL */
    int nc;
    int n_stator;        /* stator coils (the disabled mask's length) */
    int n_disabled;      /* coils disabled by wt_set_coil_disabled */
    unsigned char *disabled; /* per stator coil: 1 = its column of K is zero */
    double *gain;        /* per stator coil: A carried per A commanded (NULL: all 1), wt_set_coil_gain */
};

/* ---- little-endian reading and CRC-32 (IEEE 802.3, as zlib.crc32) ----------------------- */

static uint32_t rd32(const unsigned char *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static uint64_t rd64(const unsigned char *p)
{
    return (uint64_t)rd32(p) | ((uint64_t)rd32(p + 4) << 32);
}

static uint32_t crc32_bytes(const unsigned char *p, size_t n)
{
    uint32_t table[256];
    uint32_t c;
    size_t i;
    int k;
    for (i = 0; i < 256; i++) {
        c = (uint32_t)i;
        for (k = 0; k < 8; k++)
            c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        table[i] = c;
    }
    c = 0xFFFFFFFFu;
    for (i = 0; i < n; i++)
        c = table[(c ^ p[i]) & 0xFFu] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

static int host_is_little_endian(void)
{
    const uint32_t one = 1u;
    unsigned char b[4];
    memcpy(b, &one, 4);
    return b[0] == 1u;
}

/* ---- loading -------------------------------------------------------------------------------- */

typedef struct {
    uint32_t version, value_bytes, n_int, n_flt, header_bytes;
    uint64_t n_values, file_bytes;
    size_t int_off, flt_off, data_off, crc_off;
} layout;

/* the first n bytes of a file: a wrong magic, or too short for the header */
static int check_magic(const unsigned char *h, size_t n)
{
    if (memcmp(h, "WRENCHTB", n < 8u ? n : 8u) != 0)
        return WT_ERR_MAGIC;
    return n < HEADER_BYTES ? WT_ERR_TRUNCATED : WT_OK;
}

static int parse_header(const unsigned char *h, layout *L)
{
    if (memcmp(h, "WRENCHTB", 8) != 0)
        return WT_ERR_MAGIC;
    L->version = rd32(h + 8);
    if (L->version != WT_FORMAT_VERSION)
        return WT_ERR_VERSION;
    L->value_bytes = rd32(h + 12);
    L->n_int = rd32(h + 16);
    L->n_flt = rd32(h + 20);
    L->n_values = rd64(h + 24);
    L->file_bytes = rd64(h + 32);
    L->header_bytes = rd32(h + 40);
    if ((L->value_bytes != 8u && L->value_bytes != 4u) || L->header_bytes != HEADER_BYTES ||
        L->n_int < I_HEADER || L->n_int > 100000u || L->n_flt < F_HEADER || L->n_flt > 1000000u)
        return WT_ERR_FORMAT;
    L->int_off = HEADER_BYTES;
    L->flt_off = (L->int_off + 4u * (size_t)L->n_int + 7u) & ~(size_t)7u;
    L->data_off = (L->flt_off + 8u * (size_t)L->n_flt + 63u) & ~(size_t)63u; /* K from a 64-byte boundary */
    if (L->n_values > (uint64_t)((SIZE_MAX - L->data_off - 4u) / L->value_bytes))
        return WT_ERR_FORMAT;
    L->crc_off = L->data_off + (size_t)L->n_values * L->value_bytes;
    if (L->file_bytes != (uint64_t)L->crc_off + 4u)
        return WT_ERR_FORMAT;
    return WT_OK;
}

static int check_axes(const int32_t *ip, const double *fp, int32_t *ncorner_out, int32_t *nangle_out,
                      uint64_t *nodes_out);

/* a coil table (I_KIND 1): one coil's wrench per node, the stator's coils, the activation square */
static int check_coil_params(const int32_t *ip, const double *fp, const layout *L)
{
    int32_t ncorner, nangle, j;
    uint64_t nodes;
    int st;
    if (ip[I_NDIM] != 6 || ip[I_NCOIL] < 1 || ip[I_NCOLUMNS] < 1 || ip[I_NROWS_ST] < 1 ||
        ip[I_NSTATOR] != ip[I_NCOLUMNS] * ip[I_NROWS_ST] || ip[I_NROWS] < 1 || ip[I_NROWS] > 6 ||
        ip[I_NMAG] < 0 || ip[I_NMAG] > 100000 || ip[I_QSIGN] < -1 || ip[I_QSIGN] > 1)
        return WT_ERR_FORMAT;
    if (ip[I_NCOIL] > WT_MAX_COILS)
        return WT_ERR_UNSUPPORTED;
    if (L->n_int != (uint32_t)I_HEADER || ip[I_MAGS] != F_HEADER || ip[I_KOFF] != 0 || ip[I_CAL] != 0 || ip[I_COIL_SCALE] != 0 ||
        ip[I_STATOR] != F_HEADER + MAG_STRIDE * ip[I_NMAG] ||
        L->n_flt != (uint32_t)(ip[I_STATOR] + 3 * ip[I_NSTATOR]))
        return WT_ERR_FORMAT;
    st = check_axes(ip, fp, &ncorner, &nangle, &nodes);
    if (st != WT_OK)
        return st;
    if (nangle > 64 || !ip[I_PERIODIC + 5])
        return nangle > 64 ? WT_ERR_UNSUPPORTED : WT_ERR_FORMAT;
    if (nodes * (uint64_t)COIL_LANES != L->n_values) /* six values and two zeros per node */
        return WT_ERR_FORMAT;
    for (j = 0; j < ip[I_NROWS]; j++)
        if (ip[I_ROWS + j] < 0 || ip[I_ROWS + j] > 5)
            return WT_ERR_FORMAT;
    for (j = 0; j < (int32_t)L->n_flt; j++)
        if (!isfinite(fp[j]))
            return WT_ERR_FORMAT;
    if (!(fp[F_TOL] >= 0.0) || !(fp[F_YAW_PERIOD] > 0.0) || !(fp[F_HALF_SIDE] > 0.0) || !(fp[F_PITCH] > 0.0) ||
        !(fp[F_MARGIN] >= 0.0))
        return WT_ERR_FORMAT;
    return WT_OK;
}

/* sizes, strides, orders and coefficient counts of the axes; the corner counts and the nodes of
 * the coefficient grid */
static int check_axes(const int32_t *ip, const double *fp, int32_t *ncorner_out, int32_t *nangle_out,
                      uint64_t *nodes_out)
{
    int32_t nd = ip[I_NDIM], d, ncorner = 1, nangle = 1, taps;
    uint64_t stride = 1;
    for (d = nd - 1; d >= 0; d--) {
        int32_t size = ip[I_SIZE + d], ncoef = ip[I_NCOEF + d], order = ip[I_ORDER + d], per = ip[I_PERIODIC + d];
        if (size < 1 || (uint64_t)ip[I_STRIDE + d] != stride || (per != 0 && per != 1))
            return WT_ERR_FORMAT;
        if (size > 1 && !(fp[F_STEP + d] > 0.0))
            return WT_ERR_FORMAT;
        if (order == ORDER_LINEAR)
            taps = size > 1 ? 2 : 1;
        else if (order == ORDER_CUBIC && size >= 3)
            taps = 4;
        else
            return WT_ERR_FORMAT;
        if (ncoef != (order == ORDER_LINEAR ? size : (per ? size - 1 : size + 2)))
            return WT_ERR_FORMAT;
        stride *= (uint64_t)ncoef;
        if (stride > ((uint64_t)1 << 40))
            return WT_ERR_FORMAT;
        ncorner *= taps;
        if (d >= 3)
            nangle *= taps;
    }
    if (ncorner > WT_MAX_CORNERS)
        return WT_ERR_UNSUPPORTED;
    *ncorner_out = ncorner;
    *nangle_out = nangle;
    *nodes_out = stride;
    return WT_OK;
}

/* the parameters must describe a table the decoupler can index without going out of bounds */
static int check_params(const int32_t *ip, const double *fp, const layout *L)
{
    int32_t nd = ip[I_NDIM], nc = ip[I_NCOIL], n = ip[I_ARRAY], j, ncorner, nangle;
    uint64_t nodes;
    int st;
    if (ip[I_KIND] == 1)
        return check_coil_params(ip, fp, L);
    if (ip[I_KIND] != 0 || (nd != 5 && nd != 6))
        return WT_ERR_FORMAT;
    if (n < 1 || nc != n * n || ip[I_NXG] < 1 || ip[I_NYG] < 1 || ip[I_NCOLUMNS] < n ||
        ip[I_NROWS] < 1 || ip[I_NROWS] > 6 || ip[I_NMAG] < 0 || ip[I_NMAG] > 100000)
        return WT_ERR_FORMAT;
    if (nc > WT_MAX_COILS)
        return WT_ERR_UNSUPPORTED;
    if (L->n_int != (uint32_t)(I_HEADER + 5 * nc) || ip[I_PERM] != I_HEADER || ip[I_COILOFF] != I_HEADER + 4 * nc ||
        ip[I_GRIDS] != F_HEADER || ip[I_MAGS] != F_HEADER + ip[I_NXG] + ip[I_NYG] || ip[I_KOFF] != 0 || ip[I_CAL] != 0 || ip[I_COIL_SCALE] != 0 ||
        L->n_flt != (uint32_t)(ip[I_MAGS] + MAG_STRIDE * ip[I_NMAG]))
        return WT_ERR_FORMAT;
    st = check_axes(ip, fp, &ncorner, &nangle, &nodes);
    if (st != WT_OK)
        return st;
    if (nodes * 6u * (uint64_t)nc != L->n_values)
        return WT_ERR_FORMAT;
    for (j = 0; j < ip[I_NROWS]; j++)
        if (ip[I_ROWS + j] < 0 || ip[I_ROWS + j] > 5)
            return WT_ERR_FORMAT;
    for (j = 0; j < 4 * nc; j++)
        if (ip[I_HEADER + j] < 0 || ip[I_HEADER + j] >= nc)
            return WT_ERR_FORMAT;
    for (j = 0; j < (int32_t)L->n_flt; j++)
        if (!isfinite(fp[j]))
            return WT_ERR_FORMAT;
    if (!(fp[F_TOL] >= 0.0) || (nd == 6 && !(fp[F_YAW_PERIOD] > 0.0)) || !(fp[F_MOVER_YAW_PERIOD] >= 0.0))
        return WT_ERR_FORMAT;
    return WT_OK;
}

/* one allocation: the struct, then the file image at a 16-byte aligned offset */
static int alloc_table(size_t bytes, wt_table **out, unsigned char **image)
{
    /* the struct, then the image from a 64-byte boundary (so is K: the file aligns it to 64 bytes) */
    size_t total, head = sizeof(wt_table) + 63u;
    unsigned char *mem;
    if (bytes > SIZE_MAX - head)
        return WT_ERR_NOMEM;
    total = head + bytes;
    mem = NULL;
#ifdef WT_HUGE_PAGES
    /* a large table on 2 MiB pages (a hint the kernel may ignore): a lookup's corners lie far apart,
       and on 4 KiB pages most of them miss the TLB (-DWT_NO_HUGE_PAGES: plain malloc) */
    if (total >= ((size_t)4 << 20)) {
        void *m = NULL;
        if (posix_memalign(&m, (size_t)2 << 20, total) == 0) {
            (void)madvise(m, total, MADV_HUGEPAGE);
            mem = (unsigned char *)m;
        }
    }
#endif
    if (mem == NULL)
        mem = (unsigned char *)malloc(total);
    if (mem == NULL)
        return WT_ERR_NOMEM;
    *out = (wt_table *)(void *)mem;
    {
        uintptr_t a = (uintptr_t)(mem + sizeof(wt_table));
        *image = mem + (((a + 63u) & ~(uintptr_t)63u) - (uintptr_t)mem);
    }
    return WT_OK;
}

static int finish_load(wt_table *t, const unsigned char *img, const layout *L)
{
    const double *fpd;
    int st;
#ifdef WT_SINGLE
    uint32_t j;
#endif
    if (rd32(img + L->crc_off) != crc32_bytes(img, L->crc_off))
        return WT_ERR_CHECKSUM;
    fpd = (const double *)(const void *)(img + L->flt_off);
    t->ip = (const int32_t *)(const void *)(img + L->int_off);
    t->k64 = L->value_bytes == 8u ? (const double *)(const void *)(img + L->data_off) : NULL;
    t->k32 = L->value_bytes == 4u ? (const float *)(const void *)(img + L->data_off) : NULL;
    st = check_params(t->ip, fpd, L);
    if (st != WT_OK)
        return st;
#ifdef WT_SINGLE
    if (t->k32 == NULL)
        return WT_ERR_UNSUPPORTED; /* the single-precision build reads float32 tables (export --dtype float32) */
    t->fp_own = (wt_real *)malloc((size_t)L->n_flt * sizeof(wt_real));
    if (t->fp_own == NULL)
        return WT_ERR_NOMEM;
    for (j = 0; j < L->n_flt; j++)
        t->fp_own[j] = (wt_real)fpd[j];
    t->fp = t->fp_own;
#else
    t->fp_own = NULL;
    t->fp = fpd;
#endif
    t->nc = t->ip[I_NCOIL];
    t->n_stator = t->ip[I_KIND] == 1 ? t->ip[I_NSTATOR]
                                     : t->ip[I_NCOLUMNS] * (t->ip[I_NYG] + t->ip[I_ARRAY] - 1);
    t->n_disabled = 0;
    t->gain = NULL;
    t->disabled = (unsigned char *)calloc((size_t)(t->n_stator > 0 ? t->n_stator : 1), 1);
    if (t->disabled == NULL) {
        free(t->fp_own);
        return WT_ERR_NOMEM;
    }
    return WT_OK;
}

int wt_load_memory(const void *data, size_t size, wt_table **table)
{
    layout L;
    wt_table *t;
    unsigned char *img;
    int st;
    if (data == NULL || table == NULL)
        return WT_ERR_ARGUMENT;
    *table = NULL;
    if (!host_is_little_endian())
        return WT_ERR_UNSUPPORTED;
    st = check_magic((const unsigned char *)data, size);
    if (st == WT_OK)
        st = parse_header((const unsigned char *)data, &L);
    if (st != WT_OK)
        return st;
    if (size < L.file_bytes)
        return WT_ERR_TRUNCATED;
    if (size > L.file_bytes)
        return WT_ERR_FORMAT;
    st = alloc_table((size_t)L.file_bytes, &t, &img);
    if (st != WT_OK)
        return st;
    memcpy(img, data, (size_t)L.file_bytes);
    st = finish_load(t, img, &L);
    if (st != WT_OK) {
        free(t);
        return st;
    }
    *table = t;
    return WT_OK;
}

int wt_load(const char *path, wt_table **table)
{
    unsigned char head[HEADER_BYTES];
    layout L;
    wt_table *t;
    unsigned char *img;
    size_t got;
    long end;
    int st;
    FILE *f;
    if (path == NULL || table == NULL)
        return WT_ERR_ARGUMENT;
    *table = NULL;
    if (!host_is_little_endian())
        return WT_ERR_UNSUPPORTED;
    f = fopen(path, "rb");
    if (f == NULL)
        return WT_ERR_IO;
    got = fread(head, 1, HEADER_BYTES, f);
    st = check_magic(head, got);
    if (st == WT_OK)
        st = parse_header(head, &L);
    if (st == WT_OK && (fseek(f, 0, SEEK_END) != 0 || (end = ftell(f)) < 0))
        st = WT_ERR_IO;
    if (st == WT_OK && (uint64_t)end < L.file_bytes)
        st = WT_ERR_TRUNCATED;
    if (st == WT_OK && (uint64_t)end > L.file_bytes)
        st = WT_ERR_FORMAT;
    if (st == WT_OK)
        st = alloc_table((size_t)L.file_bytes, &t, &img);
    if (st != WT_OK) {
        fclose(f);
        return st;
    }
    if (fseek(f, 0, SEEK_SET) != 0 || fread(img, 1, (size_t)L.file_bytes, f) != (size_t)L.file_bytes) {
        fclose(f);
        free(t);
        return WT_ERR_IO;
    }
    fclose(f);
    st = finish_load(t, img, &L);
    if (st != WT_OK) {
        free(t);
        return st;
    }
    *table = t;
    return WT_OK;
}

void wt_free(wt_table *t)
{
    if (t != NULL) {
        free(t->disabled);
        free(t->gain);
        free(t->fp_own);
    }
    free(t);
}

int wt_n_stator_coils(const wt_table *t) { return t ? t->n_stator : 0; }

int wt_set_coil_disabled(wt_table *t, int coil, int disabled)
{
    if (t == NULL || coil < 0 || coil >= t->n_stator)
        return WT_ERR_ARGUMENT;
    if (disabled && !t->disabled[coil])
        t->n_disabled++;
    else if (!disabled && t->disabled[coil])
        t->n_disabled--;
    t->disabled[coil] = disabled ? 1u : 0u;
    return WT_OK;
}

int wt_coil_disabled(const wt_table *t, int coil)
{
    return (t != NULL && coil >= 0 && coil < t->n_stator) ? t->disabled[coil] : 0;
}

int wt_set_coil_gain(wt_table *t, int coil, double gain)
{
    int j;
    if (t == NULL || coil < 0 || coil >= t->n_stator || !(gain > 0.0) || gain > 1e300)
        return WT_ERR_ARGUMENT;
    if (t->gain == NULL) {
        if (gain == 1.0)
            return WT_OK;
        t->gain = (double *)malloc((size_t)t->n_stator * sizeof(double));
        if (t->gain == NULL)
            return WT_ERR_NOMEM;
        for (j = 0; j < t->n_stator; j++)
            t->gain[j] = 1.0;
    }
    t->gain[coil] = gain;
    return WT_OK;
}

double wt_coil_gain(const wt_table *t, int coil)
{
    if (t == NULL || coil < 0 || coil >= t->n_stator)
        return 0.0;
    return t->gain != NULL ? t->gain[coil] : 1.0;
}

/* each column times its coil's factor: zero for a disabled coil, else its gain (as the Python
   runtime's pinv.scale_columns) */
static void drop_disabled(const wt_table *t, const int *coils, wt_real *K, int nc)
{
    int m, r;
    if (t->n_disabled == 0 && t->gain == NULL)
        return;
    for (m = 0; m < nc; m++) {
        int c = coils[m];
        if (c < 0)
            continue;
        if (t->disabled[c]) {
            for (r = 0; r < 6; r++)
                K[r * nc + m] = WT_C(0.0);
        } else if (t->gain != NULL && t->gain[c] != 1.0) {
            wt_real s = (wt_real)t->gain[c];
            for (r = 0; r < 6; r++)
                K[r * nc + m] *= s;
        }
    }
}

const char *wt_strerror(int status)
{
    if (status == (WT_OK | WT_CLAMPED))
        return "ok, with the pose clamped into the table";
    switch (status) {
    case WT_OK: return "ok";
    case WT_ERR_NONFINITE: return "the pose has a non-finite value";
    case WT_ERR_X_RANGE: return "pose x is beyond the outermost active array";
    case WT_ERR_Y_RANGE: return "pose y is beyond the outermost active array";
    case WT_ERR_Z_RANGE: return "pose z is outside the table range";
    case WT_ERR_ROLL_RANGE: return "the first-quadrant roll is outside the table range";
    case WT_ERR_PITCH_RANGE: return "the first-quadrant pitch is outside the table range";
    case WT_ERR_IMPOSSIBLE: return "at this pose a magnet would cut through the coil top";
    case WT_ERR_SINGULAR: return "K K^T is numerically singular on the controlled rows";
    case WT_ERR_SLOTS: return "more coils in the activation square than the table has slots";
    case WT_ERR_OFF_STATOR: return "the mover centre is beyond the stator's coils";
    case WT_ERR_OVERLAP: return "two movers' magnet footprints overlap";
    case WT_ERR_CLEARANCE: return "two movers are closer than the fleet's clearance";
    case WT_ERR_ARGUMENT: return "invalid argument (NULL pointer or unknown flag)";
    case WT_ERR_IO: return "the table file cannot be opened or read";
    case WT_ERR_MAGIC: return "not a wrenchtab table (wrong magic); export one with `wrenchtab export`";
    case WT_ERR_VERSION: return "unsupported table format version; re-export it with a matching wrenchtab";
    case WT_ERR_TRUNCATED: return "the table file is truncated; export it again";
    case WT_ERR_CHECKSUM: return "the table fails its CRC-32 checksum: corrupt data; export it again";
    case WT_ERR_FORMAT: return "the table header or parameters are inconsistent; export it again";
    case WT_ERR_UNSUPPORTED: return "unsupported table or host (big-endian host, too many coils or corners)";
    case WT_ERR_NOMEM: return "out of memory while loading the table";
    default: return "unknown wrenchtab status";
    }
}

int wt_n_coils(const wt_table *t) { return t ? t->nc : 0; }
int wt_array_size(const wt_table *t) { return t ? t->ip[I_ARRAY] : 0; }
int wt_n_controlled(const wt_table *t) { return t ? t->ip[I_NROWS] : 0; }
int wt_n_axes(const wt_table *t) { return t ? t->ip[I_NDIM] : 0; }
double wt_yaw_period(const wt_table *t) { return t ? (double)t->fp[F_MOVER_YAW_PERIOD] : 0.0; }

int wt_controlled_row(const wt_table *t, int j)
{
    if (t == NULL || j < 0 || j >= t->ip[I_NROWS])
        return -1;
    return t->ip[I_ROWS + j];
}

int wt_axis(const wt_table *t, int a, double *start, double *step, int *count)
{
    if (t == NULL || a < 0 || a >= t->ip[I_NDIM])
        return WT_ERR_ARGUMENT;
    if (start) *start = t->fp[F_ORIGIN + a];
    if (step) *step = t->fp[F_STEP + a];
    if (count) *count = t->ip[I_SIZE + a];
    return WT_OK;
}

int wt_axis_order(const wt_table *t, int a)
{
    if (t == NULL || a < 0 || a >= t->ip[I_NDIM])
        return -1;
    return t->ip[I_ORDER + a];
}

/* ---- the orientation convention, R = Rx(roll) Ry(pitch) Rz(yaw), row-major --------------------- */

static void rotation_entries(wt_real roll, wt_real pitch, wt_real yaw, wt_real r[9])
{
    wt_real cr = wt_cos(roll), sr = wt_sin(roll), cp = wt_cos(pitch), sp = wt_sin(pitch), cy = wt_cos(yaw), sy = wt_sin(yaw);
    r[0] = cp * cy;
    r[1] = -cp * sy;
    r[2] = sp;
    r[3] = sr * sp * cy + cr * sy;
    r[4] = -sr * sp * sy + cr * cy;
    r[5] = -sr * cp;
    r[6] = -cr * sp * cy + sr * sy;
    r[7] = cr * sp * sy + sr * cy;
    r[8] = cr * cp;
}

/* ---- Steps 1-2: active array and the exact first-quadrant pose ------------------------------ */

static int nearest(const wt_real *grid, int n, wt_real v)
{
    int best = 0, i;
    wt_real dist = wt_fabs(grid[0] - v), d;
    for (i = 1; i < n; i++) {
        d = wt_fabs(grid[i] - v);
        if (d < dist) {
            dist = d;
            best = i;
        }
    }
    return best;
}

static wt_real mover_clearance(const wt_real *pose, const wt_real *fp, const int32_t *ip)
{
    wt_real r[9], low = INFINITY, cz, a0, a1, a2, depth, h;
    const wt_real *o;
    int m;
    rotation_entries(pose[3], pose[4], pose[5], r);
    for (m = 0; m < ip[I_NMAG]; m++) {
        o = fp + ip[I_MAGS] + m * MAG_STRIDE;
        cz = r[6] * o[MAG_CENTER] + r[7] * o[MAG_CENTER + 1] + r[8] * o[MAG_CENTER + 2];
        a0 = r[6] * o[MAG_AXES] + r[7] * o[MAG_AXES + 3] + r[8] * o[MAG_AXES + 6];
        a1 = r[6] * o[MAG_AXES + 1] + r[7] * o[MAG_AXES + 4] + r[8] * o[MAG_AXES + 7];
        a2 = r[6] * o[MAG_AXES + 2] + r[7] * o[MAG_AXES + 5] + r[8] * o[MAG_AXES + 8];
        if (o[MAG_IS_DISC] > WT_C(0.5)) {
            h = WT_C(1.0) - a2 * a2;
            depth = o[MAG_HALF + 2] * wt_fabs(a2) + o[MAG_HALF] * wt_sqrt(h > WT_C(0.0) ? h : WT_C(0.0));
        } else {
            depth = o[MAG_HALF] * wt_fabs(a0) + o[MAG_HALF + 1] * wt_fabs(a1) + o[MAG_HALF + 2] * wt_fabs(a2);
        }
        h = pose[2] + cz - depth;
        if (h < low)
            low = h;
    }
    return low;
}

/* on a quadrant boundary two rotations map the pose into Q1: the other one than k, or -1 */
static int boundary_alternative(wt_real dx, wt_real dy, int k, wt_real eps)
{
    int p0, p1;
    if (wt_fabs(dx) <= eps) {
        p0 = dy >= WT_C(0.0) ? 0 : 3;
        p1 = dy >= WT_C(0.0) ? 1 : 2;
    } else if (wt_fabs(dy) <= eps) {
        p0 = dx >= WT_C(0.0) ? 0 : 1;
        p1 = dx >= WT_C(0.0) ? 3 : 2;
    } else {
        return -1;
    }
    if (k == p0)
        return p1;
    if (k == p1)
        return p0;
    return -1;
}

static int quadrant(wt_real dx, wt_real dy)
{
    if (dx >= WT_C(0.0) && dy >= WT_C(0.0))
        return 0;
    if (dx < WT_C(0.0) && dy >= WT_C(0.0))
        return 1;
    return dx < WT_C(0.0) ? 2 : 3;
}

/* S (dx, dy) for S = Rz(-k 90 deg) */
static void rotate_xy(wt_real dx, wt_real dy, int k, wt_real *x, wt_real *y)
{
    switch (k) {
    case 0: *x = dx; *y = dy; break;
    case 1: *x = dy; *y = -dx; break;
    case 2: *x = -dx; *y = -dy; break;
    default: *x = -dy; *y = dx; break;
    }
}

/* (c, s) of S^T = [[c, s], [-s, c]] for S = Rz(-k 90 deg) */
static void back_rotation(int k, wt_real *c, wt_real *s)
{
    switch (k) {
    case 0: *c = WT_C(1.0); *s = WT_C(0.0); break;
    case 1: *c = WT_C(0.0); *s = -WT_C(1.0); break;
    case 2: *c = -WT_C(1.0); *s = WT_C(0.0); break;
    default: *c = WT_C(0.0); *s = WT_C(1.0); break;
    }
}

static wt_real boundary_eps(const wt_real *fp)
{
    return fp[F_TOL] * (fp[F_STEP] > fp[F_STEP + 1] ? fp[F_STEP] : fp[F_STEP + 1]);
}

static wt_real xy_reach(const wt_real *fp, const int32_t *ip)
{
    return fp[F_ORIGIN] + (ip[I_SIZE] - 1) * fp[F_STEP] * (WT_C(1.0) + fp[F_TOL]);
}

/* roll, pitch, yaw of S R, S = Rz(-k 90 deg): x-y-z Euler angles re-extracted, yaw modulo the period */
static void q1_angles(const wt_real *pose, const wt_real *fp, int k, wt_real *out)
{
    wt_real r[9], s00, s01, s02, s12, yaw, period, s;
    rotation_entries(pose[3], pose[4], pose[5], r);
    switch (k) {
    case 0: s00 = r[0]; s01 = r[1]; s02 = r[2]; s12 = r[5]; break;
    case 1: s00 = r[3]; s01 = r[4]; s02 = r[5]; s12 = -r[2]; break;
    case 2: s00 = -r[0]; s01 = -r[1]; s02 = -r[2]; s12 = -r[5]; break;
    default: s00 = -r[3]; s01 = -r[4]; s02 = -r[5]; s12 = r[2]; break;
    }
    out[0] = wt_atan2(-s12, r[8]);
    s = s02 < -WT_C(1.0) ? -WT_C(1.0) : (s02 > WT_C(1.0) ? WT_C(1.0) : s02);
    out[1] = wt_asin(s);
    yaw = wt_atan2(-s01, s00);
    period = fp[F_YAW_PERIOD];
    if (period > WT_C(0.0)) {
        yaw = wt_fmod(yaw, period); /* Python's floored modulo */
        if (yaw != WT_C(0.0) && yaw < WT_C(0.0))
            yaw += period;
        if (yaw >= period)
            yaw -= period;
    } else {
        yaw = WT_C(0.0);
    }
    out[2] = yaw;
}

/* q = Q1 pose relative to the array (ix, iy); info = (ix, iy, k, alternative k) */
static int q1_pose_at(const wt_real *pose, const wt_real *fp, const int32_t *ip, int ix, int iy, int k_want,
                      int clamp, wt_real *q, int *info)
{
    wt_real dx = pose[0] - fp[ip[I_GRIDS] + ix], dy = pose[1] - fp[ip[I_GRIDS] + ip[I_NXG] + iy], reach;
    int k, alt;
    if (!clamp) {
        reach = xy_reach(fp, ip);
        if (wt_fabs(dx) > reach)
            return WT_ERR_X_RANGE;
        if (wt_fabs(dy) > reach)
            return WT_ERR_Y_RANGE;
    }
    k = quadrant(dx, dy);
    alt = boundary_alternative(dx, dy, k, boundary_eps(fp));
    if (k_want >= 0) {
        alt = k_want == alt ? k : alt;
        k = k_want;
    }
    rotate_xy(dx, dy, k, &q[0], &q[1]);
    q[2] = pose[2];
    q1_angles(pose, fp, k, q + 3);
    info[0] = ix;
    info[1] = iy;
    info[2] = k;
    info[3] = alt;
    return WT_OK;
}

/* ---- Step 3: tensor-product interpolation, linear or cubic B-spline per axis -------------------- */

/* taps of axis d at v: weights tw[], coefficient offsets (index * stride) to[]; count or -1; *moved = 1
   when clamp moved v into the axis' range */
static int axis_taps(const wt_real *fp, const int32_t *ip, int d, wt_real v, int clamp, wt_real *tw, long long *to,
                     int *moved)
{
    int n = ip[I_SIZE + d], i, j, m;
    wt_real v0 = fp[F_ORIGIN + d], t, tol, top, r, u, um, u2, u3;
    long long stride = ip[I_STRIDE + d];
    if (n == 1) {
        if (wt_fabs(v - v0) <= WT_ON_NODE || clamp) {
            if (wt_fabs(v - v0) > WT_ON_NODE)
                *moved = 1;
            tw[0] = WT_C(1.0);
            to[0] = 0;
            return 1;
        }
        return -1;
    }
    t = (v - v0) / fp[F_STEP + d];
    tol = fp[F_TOL];
#ifdef WT_SINGLE
    if (tol < WT_TOL_MIN)
        tol = WT_TOL_MIN;
#endif
    if (t < WT_C(0.0)) {
        if (t < -tol) {
            if (!clamp)
                return -1;
            *moved = 1;
        }
        t = WT_C(0.0);
    }
    top = n - WT_C(1.0);
    if (t > top) {
        if (t > top + tol) {
            if (!clamp)
                return -1;
            *moved = 1;
        }
        t = top;
    }
    r = wt_floor(t + WT_C(0.5));
    if (wt_fabs(t - r) <= tol) /* on a node up to the rounding of the Euler round trip */
        t = r;
    i = (int)wt_floor(t);
    if (i > n - 2)
        i = n - 2;
    u = t - i;
    if (ip[I_ORDER + d] == ORDER_LINEAR) {
        tw[0] = WT_C(1.0) - u;
        tw[1] = u;
        to[0] = (long long)i * stride;
        to[1] = (long long)(i + 1) * stride;
        return 2;
    }
    um = WT_C(1.0) - u;
    u2 = u * u;
    u3 = u2 * u;
    tw[0] = um * um * um / WT_C(6.0);
    tw[1] = (WT_C(3.0) * u3 - WT_C(6.0) * u2 + WT_C(4.0)) / WT_C(6.0);
    tw[2] = (-WT_C(3.0) * u3 + WT_C(3.0) * u2 + WT_C(3.0) * u + WT_C(1.0)) / WT_C(6.0);
    tw[3] = u3 / WT_C(6.0);
    if (ip[I_PERIODIC + d]) {
        m = ip[I_NCOEF + d];
        for (j = 0; j < 4; j++)
            to[j] = (long long)((i - 1 + j + m) % m) * stride;
    } else {
        for (j = 0; j < 4; j++)
            to[j] = (long long)(i + j) * stride;
    }
    return 4;
}

/* taps of every axis at the Q1 pose q (axis d at [MAX_TAPS d]); a status naming the first axis out of range */
static int table_taps(const wt_real *fp, const int32_t *ip, const wt_real *q, int clamp, wt_real *tw, long long *to,
                      int *nt, int *moved)
{
    int d, k;
    for (d = 0; d < ip[I_NDIM]; d++) {
        k = axis_taps(fp, ip, d, q[d], clamp, tw + MAX_TAPS * d, to + MAX_TAPS * d, moved);
        if (k < 0)
            return WT_ERR_X_RANGE + d;
        nt[d] = k;
    }
    return WT_OK;
}

/* the corners of the cell over axes d0 .. d1-1: the tensor product of their taps, the first axis
 * running fastest */
static int corners(const wt_real *tw, const long long *to, const int *nt, int d0, int d1, wt_real *cw, long long *co)
{
    int m = 1, d, c, j;
    wt_real w;
    long long o;
    cw[0] = WT_C(1.0);
    co[0] = 0;
    for (d = d0; d < d1; d++) {
        for (c = 0; c < m; c++) {
            w = cw[c];
            o = co[c];
            for (j = 0; j < nt[d]; j++) {
                cw[j * m + c] = w * tw[MAX_TAPS * d + j];
                co[j * m + c] = o + to[MAX_TAPS * d + j];
            }
        }
        m *= nt[d];
    }
    return m;
}

/* acc = sum of the weighted corners' 6 n coefficients, in the Python runtime's order: zero
 * weights dropped, then eight corners per pass */
static void accumulate(const wt_table *t, int n, wt_real *cw, long long *co, wt_real *acc)
{
    int m96 = 6 * t->nc, m = 0, c, j;
    for (c = 0; c < n; c++) {
        if (cw[c] != WT_C(0.0)) {
            cw[m] = cw[c];
            co[m] = co[c] * m96;
            m++;
        }
    }
    for (j = 0; j < m96; j++)
        acc[j] = WT_C(0.0);
    c = 0;
#ifndef WT_SINGLE /* the single-precision build reads float32 tables only */
    if (t->k64 != NULL) {
        const double *k = t->k64;
        for (; c + 8 <= m; c += 8) {
            const double *s0 = k + co[c], *s1 = k + co[c + 1], *s2 = k + co[c + 2], *s3 = k + co[c + 3];
            const double *s4 = k + co[c + 4], *s5 = k + co[c + 5], *s6 = k + co[c + 6], *s7 = k + co[c + 7];
            wt_real w0 = cw[c], w1 = cw[c + 1], w2 = cw[c + 2], w3 = cw[c + 3];
            wt_real w4 = cw[c + 4], w5 = cw[c + 5], w6 = cw[c + 6], w7 = cw[c + 7];
            for (j = 0; j < m96; j++)
                acc[j] += ((w0 * s0[j] + w1 * s1[j]) + (w2 * s2[j] + w3 * s3[j]))
                          + ((w4 * s4[j] + w5 * s5[j]) + (w6 * s6[j] + w7 * s7[j]));
        }
        for (; c < m; c++) {
            const double *s0 = k + co[c];
            for (j = 0; j < m96; j++)
                acc[j] += cw[c] * (wt_real)s0[j];
        }
    } else
#endif
    {
        const float *k = t->k32;
        for (; c + 8 <= m; c += 8) {
            const float *s0 = k + co[c], *s1 = k + co[c + 1], *s2 = k + co[c + 2], *s3 = k + co[c + 3];
            const float *s4 = k + co[c + 4], *s5 = k + co[c + 5], *s6 = k + co[c + 6], *s7 = k + co[c + 7];
            wt_real w0 = cw[c], w1 = cw[c + 1], w2 = cw[c + 2], w3 = cw[c + 3];
            wt_real w4 = cw[c + 4], w5 = cw[c + 5], w6 = cw[c + 6], w7 = cw[c + 7];
            for (j = 0; j < m96; j++)
                acc[j] += ((w0 * (wt_real)s0[j] + w1 * (wt_real)s1[j]) + (w2 * (wt_real)s2[j] + w3 * (wt_real)s3[j]))
                          + ((w4 * (wt_real)s4[j] + w5 * (wt_real)s5[j]) + (w6 * (wt_real)s6[j] + w7 * (wt_real)s7[j]));
        }
        for (; c < m; c++) {
            const float *s0 = k + co[c];
            for (j = 0; j < m96; j++)
                acc[j] += cw[c] * (wt_real)s0[j];
        }
    }
}

/* ---- Step 4: K+ = A^T (A A^T)^-1 on the controlled rows A, row-equilibrated Cholesky --------- */

static int pinv_rows(const wt_real *K, int nc, const int32_t *ip, wt_real *Kp)
{
    int r = ip[I_NROWS], a, b, c, u;
    wt_real inv[6], d_inv[6], G[36], Y[6 * WT_MAX_COILS], s, l, sa;
    for (a = 0; a < r; a++) {
        const wt_real *ka = K + ip[I_ROWS + a] * nc;
        for (b = 0; b <= a; b++) {
            const wt_real *kb = K + ip[I_ROWS + b] * nc;
            s = WT_C(0.0);
            for (c = 0; c < nc; c++)
                s += ka[c] * kb[c];
            G[a * 6 + b] = s;
        }
    }
    for (a = 0; a < r; a++) {
        if (!(G[a * 7] > WT_C(0.0)))
            return WT_ERR_SINGULAR;
        inv[a] = WT_C(1.0) / wt_sqrt(G[a * 7]);
    }
    for (a = 0; a < r; a++) {
        for (b = 0; b <= a; b++)
            G[a * 6 + b] *= inv[a] * inv[b];
        sa = inv[a];
        for (c = 0; c < nc; c++)
            Y[a * nc + c] = K[ip[I_ROWS + a] * nc + c] * sa;
    }
    for (a = 0; a < r; a++) { /* Cholesky, in place */
        s = G[a * 6 + a];
        for (u = 0; u < a; u++)
            s -= G[a * 6 + u] * G[a * 6 + u];
        if (!(s > WT_PIVOT))
            return WT_ERR_SINGULAR;
        G[a * 6 + a] = wt_sqrt(s);
        d_inv[a] = WT_C(1.0) / G[a * 6 + a];
        for (b = a + 1; b < r; b++) {
            s = G[b * 6 + a];
            for (u = 0; u < a; u++)
                s -= G[b * 6 + u] * G[a * 6 + u];
            G[b * 6 + a] = s * d_inv[a];
        }
    }
    for (a = 0; a < r; a++) { /* forward: Y <- L^-1 Y */
        for (u = 0; u < a; u++) {
            l = G[a * 6 + u];
            for (c = 0; c < nc; c++)
                Y[a * nc + c] -= l * Y[u * nc + c];
        }
        for (c = 0; c < nc; c++)
            Y[a * nc + c] *= d_inv[a];
    }
    for (a = r - 1; a >= 0; a--) { /* backward: Y <- L^-T Y */
        for (u = a + 1; u < r; u++) {
            l = G[u * 6 + a];
            for (c = 0; c < nc; c++)
                Y[a * nc + c] -= l * Y[u * nc + c];
        }
        for (c = 0; c < nc; c++)
            Y[a * nc + c] *= d_inv[a];
    }
    for (c = 0; c < 6 * nc; c++)
        Kp[c] = WT_C(0.0);
    for (a = 0; a < r; a++)
        for (c = 0; c < nc; c++)
            Kp[c * 6 + ip[I_ROWS + a]] = Y[a * nc + c] * inv[a];
    return WT_OK;
}

/* ---- coil tables: one coil's wrench in the mover frame, every coil of the activation square ----- */

/* roll, pitch, yaw of S R^T, S = Rz(-k 90 deg): a coil's orientation in the mover frame, turned
 * into the first quadrant; yaw modulo the coil's period */
static void coil_angles(const wt_real *r, int k, wt_real period, wt_real *out)
{
    wt_real q00, q01, q02, q12, s, yaw;
    switch (k) {
    case 0: q00 = r[0]; q01 = r[3]; q02 = r[6]; q12 = r[7]; break;
    case 1: q00 = r[1]; q01 = r[4]; q02 = r[7]; q12 = -r[6]; break;
    case 2: q00 = -r[0]; q01 = -r[3]; q02 = -r[6]; q12 = -r[7]; break;
    default: q00 = -r[1]; q01 = -r[4]; q02 = -r[7]; q12 = r[6]; break;
    }
    out[0] = wt_atan2(-q12, r[8]);
    s = q02 < -WT_C(1.0) ? -WT_C(1.0) : (q02 > WT_C(1.0) ? WT_C(1.0) : q02);
    out[1] = wt_asin(s);
    yaw = wt_fmod(wt_atan2(-q01, q00), period); /* Python's floored modulo */
    if (yaw != WT_C(0.0) && yaw < WT_C(0.0))
        yaw += period;
    if (yaw >= period)
        yaw -= period;
    out[2] = yaw;
}

/* indices i in [0, n) with first + i step within [p + lo, p + hi] */
static void candidate_range(wt_real p, wt_real lo, wt_real hi, wt_real first, wt_real step, int n, int *i0, int *i1)
{
    wt_real a = (p + lo - first) / step, b = (p + hi - first) / step, t;
    if (a > b) {
        t = a;
        a = b;
        b = t;
    }
    *i0 = (int)wt_ceil(a) > 0 ? (int)wt_ceil(a) : 0;
    *i1 = (int)wt_floor(b) < n - 1 ? (int)wt_floor(b) : n - 1;
}

typedef struct {
    int have[4], status[4], nang[4];
    wt_real aw[4][64];
    long long ao[4][64];
} angle_cache;

static void coil_angle_corners(const wt_real *fp, const int32_t *ip, const wt_real *r, int k, int clamp, angle_cache *ac,
                               int *moved)
{
    wt_real ang[3], tw[6 * MAX_TAPS], cw[64];
    long long to[6 * MAX_TAPS], co[64];
    int nt[6], d, kk, c, m;
    coil_angles(r, k, fp[F_YAW_PERIOD], ang);
    ac->status[k] = WT_OK;
    for (d = 3; d < 6; d++) {
        kk = axis_taps(fp, ip, d, ang[d - 3], clamp, tw + MAX_TAPS * d, to + MAX_TAPS * d, moved);
        if (kk < 0) {
            ac->status[k] = WT_ERR_X_RANGE + d;
            break;
        }
        nt[d] = kk;
    }
    if (ac->status[k] == WT_OK) {
        m = corners(tw, to, nt, 3, 6, cw, co);
        for (c = 0; c < m; c++) {
            ac->aw[k][c] = cw[c];
            ac->ao[k][c] = co[c] * COIL_LANES;
        }
        ac->nang[k] = m;
    }
    ac->have[k] = 1;
}

#if defined(__STDC_VERSION__) && __STDC_VERSION__ >= 199901L
#define WT_RESTRICT restrict
#else
#define WT_RESTRICT
#endif

/* One chunk of up to eight position corners (weights qw, offsets qb) of a column: per position
 * p and lane l, s_pl = the sum over the angle corners c, in order, of aw_c * k[qb_p + ao_c + l];
 * then r_l = the sum over p, in order, of qw_p * s_pl, from zero -- the Python runtime's order
 * (simd.cell_sum8). The angle corners are the outer loop: the eight positions' reads of one
 * angle corner are independent, so many table reads are in flight at once. */
#define CHUNK_SUM(NAME, T)                                                                          \
    static void NAME(const T *WT_RESTRICT k, const wt_real *WT_RESTRICT qw,                         \
                     const long long *WT_RESTRICT qb, int np, const wt_real *WT_RESTRICT aw,        \
                     const long long *WT_RESTRICT ao, int n, wt_real *WT_RESTRICT r)                \
    {                                                                                               \
        wt_real s[8][6];                                                                            \
        int c, p, l;                                                                                \
        for (p = 0; p < np; p++)                                                                    \
            for (l = 0; l < 6; l++)                                                                 \
                s[p][l] = WT_C(0.0);                                                                \
        for (c = 0; c < n; c++) {                                                                   \
            const wt_real wc = aw[c];                                                               \
            const T *v0 = k + ao[c];                                                                \
            for (p = 0; p < np; p++) {                                                              \
                const T *v = v0 + qb[p];                                                            \
                for (l = 0; l < 6; l++)                                                             \
                    s[p][l] = s[p][l] + wc * (wt_real)v[l];                                         \
            }                                                                                       \
        }                                                                                           \
        for (l = 0; l < 6; l++)                                                                     \
            r[l] = WT_C(0.0);                                                                       \
        for (p = 0; p < np; p++)                                                                    \
            for (l = 0; l < 6; l++)                                                                 \
                r[l] = r[l] + qw[p] * s[p][l];                                                      \
    }

#ifndef WT_SINGLE
CHUNK_SUM(chunk_sum64, double)
#endif
CHUNK_SUM(chunk_sum32, float)

/* c = R^T (o - p): a stator point o in the frame of a mover at pose p (rotation entries r)
   (physics/kernels/coil_frame.py mover_frame_point) */
static void mover_frame_point(const wt_real *r, const wt_real *o, const wt_real *pose, wt_real *cx, wt_real *cy,
                              wt_real *cz)
{
    wt_real dx = o[0] - pose[0], dy = o[1] - pose[1], dz = o[2] - pose[2];
    *cx = r[0] * dx + r[3] * dy + r[6] * dz;
    *cy = r[1] * dx + r[4] * dy + r[7] * dz;
    *cz = r[2] * dx + r[5] * dy + r[8] * dz;
}

/* one coil at (cx, cy, cz) in the mover frame (rotation entries r): its column of K (system frame,
   before the coil's factor) into K[row * stride + slot] (runtime/kernels/coil_lookup.py coil_column) */
static int coil_column(const wt_table *t, const wt_real *r, wt_real cx, wt_real cy, wt_real cz, int clamp,
                       angle_cache *ac, int *moved, wt_real *K, int stride, int slot)
{
    const int32_t *ip = t->ip;
    const wt_real *fp = t->fp;
    wt_real tw[6 * MAX_TAPS], qx, qy, w[6], r8[6], qw[8], ca, sa, sign, f0, f1, f2, t0, t1, t2;
    long long to[6 * MAX_TAPS], qb[8];
    int nt[6], qsign = ip[I_QSIGN], k, d, kk, ix, iy, iz, lane, np8, left;
#ifndef WT_SINGLE
    const double *k64 = t->k64;
#endif
    const float *k32 = t->k32;
    if (qsign != 0) {
        if (cx >= WT_C(0.0) && cy >= WT_C(0.0))
            k = 0;
        else if (cx < WT_C(0.0) && cy >= WT_C(0.0))
            k = 1;
        else
            k = cx < WT_C(0.0) ? 2 : 3;
    } else {
        k = 0;
    }
    rotate_xy(cx, cy, k, &qx, &qy);
    if (!ac->have[k])
        coil_angle_corners(fp, ip, r, k, clamp, ac, moved);
    for (d = 0; d < 3; d++) {
        kk = axis_taps(fp, ip, d, d == 0 ? qx : (d == 1 ? qy : cz), clamp, tw + MAX_TAPS * d, to + MAX_TAPS * d,
                       moved);
        if (kk < 0)
            return WT_ERR_X_RANGE + d;
        nt[d] = kk;
    }
    if (ac->status[k] != WT_OK)
        return ac->status[k];
    for (lane = 0; lane < 6; lane++)
        w[lane] = WT_C(0.0);
    /* position corners (x fastest) in chunks of eight: each chunk's weighted sum starts from
       zero and is then added to the column, as the Python runtime does */
    np8 = 0;
    left = nt[0] * nt[1] * nt[2];
    for (iz = 0; iz < nt[2]; iz++) {
        wt_real wz = tw[2 * MAX_TAPS + iz];
        long long oz = to[2 * MAX_TAPS + iz];
        for (iy = 0; iy < nt[1]; iy++) {
            wt_real wy = tw[MAX_TAPS + iy];
            long long oyz = to[MAX_TAPS + iy] + oz;
            for (ix = 0; ix < nt[0]; ix++) {
                qw[np8] = (tw[ix] * wy) * wz;
                qb[np8] = (to[ix] + oyz) * COIL_LANES;
                left--;
                if (++np8 == 8 || left == 0) {
#ifndef WT_SINGLE
                    if (k64 != NULL)
                        chunk_sum64(k64, qw, qb, np8, ac->aw[k], ac->ao[k], ac->nang[k], r8);
                    else
#endif
                        chunk_sum32(k32, qw, qb, np8, ac->aw[k], ac->ao[k], ac->nang[k], r8);
                    for (lane = 0; lane < 6; lane++)
                        w[lane] += r8[lane];
                    np8 = 0;
                }
            }
        }
    }
    back_rotation(k, &ca, &sa);
    sign = (qsign >= 0 || k % 2 == 0) ? WT_C(1.0) : -WT_C(1.0);
    f0 = sign * (ca * w[0] + sa * w[1]);
    f1 = sign * (-sa * w[0] + ca * w[1]);
    f2 = sign * w[2];
    t0 = sign * (ca * w[3] + sa * w[4]);
    t1 = sign * (-sa * w[3] + ca * w[4]);
    t2 = sign * w[5];
    K[slot] = r[0] * f0 + r[1] * f1 + r[2] * f2;
    K[stride + slot] = r[3] * f0 + r[4] * f1 + r[5] * f2;
    K[2 * stride + slot] = r[6] * f0 + r[7] * f1 + r[8] * f2;
    K[3 * stride + slot] = r[0] * t0 + r[1] * t1 + r[2] * t2;
    K[4 * stride + slot] = r[3] * t0 + r[4] * t1 + r[5] * t2;
    K[5 * stride + slot] = r[6] * t0 + r[7] * t1 + r[8] * t2;
    return WT_OK;
}

static int coil_decouple(const wt_table *t, const wt_real *pose, int clamp, int *coils, wt_real *K, wt_real *K_pinv,
                         int *moved)
{
    const int32_t *ip = t->ip;
    const wt_real *fp = t->fp;
    wt_real r[9], half = fp[F_HALF_SIDE], pitch = fp[F_PITCH], x0 = fp[F_STATOR_X0];
    wt_real y0 = fp[F_STATOR_Y0], reach, cx, cy, cz;
    int slots = ip[I_NCOIL], ncol = ip[I_NCOLUMNS], nrow = ip[I_NROWS_ST];
    int c0, c1, r0, r1, row, col, j, k, slot = 0, d, m, st;
    angle_cache ac;
    for (k = 0; k < 4; k++)
        ac.have[k] = 0;
    rotation_entries(pose[3], pose[4], pose[5], r);
    if (pose[0] < x0 - WT_C(0.5) * pitch || pose[0] > x0 + (ncol - WT_C(0.5)) * pitch)
        return WT_ERR_OFF_STATOR;
    if (pose[1] > y0 + WT_C(0.5) * pitch || pose[1] < y0 - (nrow - WT_C(0.5)) * pitch)
        return WT_ERR_OFF_STATOR;
    reach = half * wt_sqrt(WT_C(2.0)) + fp[F_MARGIN] + WT_C(0.05) * pitch;
    candidate_range(pose[0], -reach, reach, x0, pitch, ncol, &c0, &c1);
    candidate_range(pose[1], -reach, reach, y0, -pitch, nrow, &r0, &r1);
    for (row = r0; row <= r1; row++) {
        for (col = c0; col <= c1; col++) {
            const wt_real *o;
            j = row * ncol + col;
            o = fp + ip[I_STATOR] + 3 * j;
            mover_frame_point(r, o, pose, &cx, &cy, &cz);
            if (wt_fabs(cx) > half || wt_fabs(cy) > half)
                continue;
            if (slot == slots)
                return WT_ERR_SLOTS;
            st = coil_column(t, r, cx, cy, cz, clamp, &ac, moved, K, slots, slot);
            if (st != WT_OK)
                return st;
            coils[slot] = j;
            slot++;
        }
    }
    for (m = slot; m < slots; m++) {
        coils[m] = -1;
        for (d = 0; d < 6; d++)
            K[d * slots + m] = WT_C(0.0);
    }
    drop_disabled(t, coils, K, slots);
    return K_pinv == NULL ? WT_OK : pinv_rows(K, slots, ip, K_pinv);
}

/* ---- the whole control cycle -------------------------------------------------------------------- */

static int decouple(const wt_table *t, const wt_real pose[6], int clamp, int *coils, wt_real *K, wt_real *K_pinv,
                    int *moved);

int wt_decouple_ex(const wt_table *t, const wt_real pose[6], unsigned flags, int *coils, wt_real *K,
                   wt_real *K_pinv)
{
    int moved = 0, status;
    if (t == NULL || pose == NULL || coils == NULL || K == NULL || K_pinv == NULL || (flags & ~WT_CLAMP) != 0u)
        return WT_ERR_ARGUMENT;
    status = decouple(t, pose, (flags & WT_CLAMP) != 0u, coils, K, K_pinv, &moved);
    return status == WT_OK && moved ? (WT_OK | WT_CLAMPED) : status;
}

/* K (and K_pinv unless it is NULL: K alone) at ``pose``; ``moved``: whether clamp moved a value */
static int decouple(const wt_table *t, const wt_real pose[6], int clamp, int *coils, wt_real *K, wt_real *K_pinv,
                    int *moved)
{
    const int32_t *ip;
    const wt_real *fp;
    wt_real q[6], tw[6 * MAX_TAPS], acc[6 * WT_MAX_COILS], cw[WT_MAX_CORNERS], ca, sa, a, b;
    long long to[6 * MAX_TAPS], co[WT_MAX_CORNERS];
    int nt[6], info[4], status, first = WT_OK, attempt, nc, k, m, j, pbase, first_coil, n, ix, iy;
    ip = t->ip;
    fp = t->fp;
    for (k = 0; k < 6; k++)
        if (!isfinite(pose[k]))
            return WT_ERR_NONFINITE;
    if (ip[I_KIND] == 1) {
        if (mover_clearance(pose, fp, ip) < WT_C(0.0))
            return WT_ERR_IMPOSSIBLE;
        return coil_decouple(t, pose, clamp, coils, K, K_pinv, moved);
    }
    ix = nearest(fp + ip[I_GRIDS], ip[I_NXG], pose[0]);
    iy = nearest(fp + ip[I_GRIDS] + ip[I_NXG], ip[I_NYG], pose[1]);
    status = q1_pose_at(pose, fp, ip, ix, iy, -1, clamp, q, info);
    if (status != WT_OK)
        return status;
    nc = t->nc;
    for (attempt = 0; attempt < 2; attempt++) {
        status = table_taps(fp, ip, q, clamp, tw, to, nt, moved);
        if (status == WT_OK)
            break;
        if (attempt == 1)
            return first;
        if (info[3] < 0)
            return status;
        /* on a quadrant boundary: the other rotation may land inside the table's angle box */
        first = status;
        q1_pose_at(pose, fp, ip, info[0], info[1], info[3], clamp, q, info);
    }
    if (mover_clearance(pose, fp, ip) < WT_C(0.0))
        return WT_ERR_IMPOSSIBLE;
    n = corners(tw, to, nt, 0, ip[I_NDIM], cw, co);
    accumulate(t, n, cw, co, acc);
    /* rows back by S^T, columns remapped (paper eqs. 25-26) */
    k = info[2];
    back_rotation(k, &ca, &sa);
    pbase = ip[I_PERM] + k * nc;
    first_coil = info[1] * ip[I_NCOLUMNS] + info[0];
    for (m = 0; m < nc; m++) {
        j = ip[pbase + m];
        coils[m] = first_coil + ip[ip[I_COILOFF] + m];
        a = acc[j];
        b = acc[nc + j];
        K[m] = ca * a + sa * b;
        K[nc + m] = -sa * a + ca * b;
        K[2 * nc + m] = acc[2 * nc + j];
        a = acc[3 * nc + j];
        b = acc[4 * nc + j];
        K[3 * nc + m] = ca * a + sa * b;
        K[4 * nc + m] = -sa * a + ca * b;
        K[5 * nc + m] = acc[5 * nc + j];
    }
    drop_disabled(t, coils, K, nc);
    return K_pinv == NULL ? WT_OK : pinv_rows(K, nc, ip, K_pinv);
}

int wt_decouple(const wt_table *t, const wt_real pose[6], int *coils, wt_real *K, wt_real *K_pinv)
{
    return wt_decouple_ex(t, pose, 0u, coils, K, K_pinv);
}

/* ---- several movers on one stator (wt_fleet; wrenchtab.Fleet, runtime/kernels/fleet.py) ------- */

/* a coil table's reach (runtime/kernels/coil_lookup.py table_reach) */
static wt_real table_reach(const wt_real *fp, const int32_t *ip)
{
    wt_real reach = WT_C(0.0), lo, hi, v;
    int d;
    for (d = 0; d < 2; d++) {
        lo = fp[F_ORIGIN + d];
        hi = lo + (ip[I_SIZE + d] - 1) * fp[F_STEP + d];
        v = ip[I_QSIGN] != 0 ? hi : (-lo < hi ? -lo : hi);
        reach = d == 0 || v < reach ? v : reach;
    }
    return reach;
}

struct wt_fleet {
    const wt_table *t;
    int n, nc, w;              /* movers, slots per mover, slots with the links (nc + (n - 1) nc or nc) */
    double bounds[4], clearance, radius;
    wt_real *K, *KpT;          /* (n, 6, w): each mover's K and K+ transposed */
    int *coils;                /* (n, w) */
    int *owner, *colof, *parent;
    wt_real *work;
    int rows[6];
};

int wt_fleet_new(const wt_table *t, int n_movers, const double bounds[4], double clearance, wt_fleet **fleet)
{
    wt_fleet *f;
    int k, R, m;
    if (t == NULL || fleet == NULL || bounds == NULL || n_movers < 1 || n_movers > WT_MAX_MOVERS ||
        !(clearance >= 0.0))
        return WT_ERR_ARGUMENT;
    f = (wt_fleet *)calloc(1, sizeof *f);
    if (f == NULL)
        return WT_ERR_NOMEM;
    f->t = t;
    f->n = n_movers;
    f->nc = t->nc;
    for (k = 0; k < 4; k++)
        f->bounds[k] = bounds[k];
    f->clearance = clearance;
    f->radius = sqrt(fmax(fabs(bounds[0]), fabs(bounds[1])) * fmax(fabs(bounds[0]), fabs(bounds[1])) +
                     fmax(fabs(bounds[2]), fabs(bounds[3])) * fmax(fabs(bounds[2]), fabs(bounds[3])));
    R = 6 * n_movers;
    m = n_movers * t->nc;
    f->w = t->nc;
    if (n_movers > 1 && t->ip[I_KIND] == 1 && table_reach(t->fp, t->ip) > t->fp[F_HALF_SIDE])
        f->w = t->nc * n_movers;
    f->K = (wt_real *)calloc((size_t)(6 * n_movers * f->w), sizeof(wt_real));
    f->KpT = (wt_real *)calloc((size_t)(6 * n_movers * f->w), sizeof(wt_real));
    f->coils = (int *)calloc((size_t)(n_movers * f->w), sizeof(int));
    f->owner = (int *)malloc((size_t)t->n_stator * sizeof(int));
    f->colof = (int *)malloc((size_t)t->n_stator * sizeof(int));
    f->parent = (int *)calloc((size_t)n_movers, sizeof(int));
    f->work = (wt_real *)calloc((size_t)(R * m + R + R * R), sizeof(wt_real));
    if (!f->K || !f->KpT || !f->coils || !f->owner || !f->colof || !f->parent || !f->work) {
        wt_fleet_free(f);
        return WT_ERR_NOMEM;
    }
    for (k = 0; k < t->n_stator; k++)
        f->owner[k] = f->colof[k] = -1;
    for (k = 0; k < 6; k++)
        f->rows[k] = 0;
    for (k = 0; k < wt_n_controlled(t); k++)
        f->rows[wt_controlled_row(t, k)] = 1;
    *fleet = f;
    return WT_OK;
}

void wt_fleet_free(wt_fleet *f)
{
    if (f == NULL)
        return;
    free(f->K);
    free(f->KpT);
    free(f->coils);
    free(f->owner);
    free(f->colof);
    free(f->parent);
    free(f->work);
    free(f);
}

static void fleet_corners(const double b[4], const wt_real *pose, double out[4][2])
{
    double c = cos((double)pose[5]), s = sin((double)pose[5]), x, y;
    int i;
    for (i = 0; i < 4; i++) {
        x = (i == 0 || i == 3) ? b[0] : b[1];
        y = i < 2 ? b[2] : b[3];
        out[i][0] = c * x - s * y + (double)pose[0];
        out[i][1] = s * x + c * y + (double)pose[1];
    }
}

static int fleet_separated(double a[4][2], double b[4][2])
{
    int q, i, j, v;
    for (q = 0; q < 2; q++) {
        double (*p)[2] = q == 0 ? a : b;
        for (i = 0; i < 4; i++) {
            double nx, ny, amin = 1e300, amax = -1e300, bmin = 1e300, bmax = -1e300;
            j = (i + 1) % 4;
            nx = p[i][1] - p[j][1];
            ny = p[j][0] - p[i][0];
            for (v = 0; v < 4; v++) {
                double pa = a[v][0] * nx + a[v][1] * ny, pb = b[v][0] * nx + b[v][1] * ny;
                amin = fmin(amin, pa);
                amax = fmax(amax, pa);
                bmin = fmin(bmin, pb);
                bmax = fmax(bmax, pb);
            }
            if (amax <= bmin || bmax <= amin)
                return 1;
        }
    }
    return 0;
}

static double fleet_gap(double a[4][2], double b[4][2])
{
    double d = 1e300;
    int q, v, i, j;
    for (q = 0; q < 2; q++) {
        double (*p)[2] = q == 0 ? a : b, (*e)[2] = q == 0 ? b : a;
        for (v = 0; v < 4; v++)
            for (i = 0; i < 4; i++) {
                double ex, ey, t, dx, dy;
                j = (i + 1) % 4;
                ex = e[j][0] - e[i][0];
                ey = e[j][1] - e[i][1];
                t = ((p[v][0] - e[i][0]) * ex + (p[v][1] - e[i][1]) * ey) / (ex * ex + ey * ey);
                t = fmin(1.0, fmax(0.0, t));
                dx = p[v][0] - e[i][0] - t * ex;
                dy = p[v][1] - e[i][1] - t * ey;
                d = fmin(d, sqrt(dx * dx + dy * dy));
            }
    }
    return d;
}

/* mover k's columns of the other movers' active coils within its table's reach beyond its own
   square, into its slots nc .. (runtime/kernels/coil_lookup.py link_columns); returns a status */
static int fleet_links(wt_fleet *f, const wt_real *pose, int clamp, int k)
{
    const wt_table *t = f->t;
    const int32_t *ip = t->ip;
    const wt_real *fp = t->fp;
    int n = f->nc, w = f->w, N = f->n, other, s, q, c, links = 0, st = WT_OK, moved = 0;
    int *mine = f->coils + k * w;
    wt_real r[9], half = fp[F_HALF_SIDE], reach = table_reach(fp, ip), col[6], cx, cy, cz;
    angle_cache ac;
    for (s = n; s < w; s++) {
        mine[s] = -1;
        for (q = 0; q < 6; q++)
            f->K[(k * 6 + q) * w + s] = WT_C(0.0);
    }
    if (!(reach > half))
        return WT_OK;
    for (q = 0; q < 4; q++)
        ac.have[q] = 0;
    rotation_entries(pose[3], pose[4], pose[5], r);
    for (s = 0; s < n; s++)
        if (mine[s] >= 0)
            f->colof[mine[s]] = k;
    for (other = 0; other < N && st == WT_OK; other++) {
        if (other == k)
            continue;
        for (s = 0; s < n && st == WT_OK; s++) {
            const wt_real *o;
            c = f->coils[other * w + s];
            if (c < 0 || f->colof[c] >= 0)
                continue;
            o = fp + ip[I_STATOR] + 3 * c;
            mover_frame_point(r, o, pose, &cx, &cy, &cz);
            if (wt_fabs(cx) > reach || wt_fabs(cy) > reach || (wt_fabs(cx) <= half && wt_fabs(cy) <= half))
                continue;
            st = coil_column(t, r, cx, cy, cz, clamp, &ac, &moved, col, 1, 0);
            if (st != WT_OK)
                continue;
            drop_disabled(t, &c, col, 1);
            f->colof[c] = k;
            mine[n + links] = c;
            for (q = 0; q < 6; q++)
                f->K[(k * 6 + q) * w + n + links] = col[q];
            links++;
        }
    }
    for (s = 0; s < n + links; s++)
        if (mine[s] >= 0)
            f->colof[mine[s]] = -1;
    return st;
}

static int fleet_root(const int *parent, int k)
{
    while (parent[k] != k)
        k = parent[k];
    return k;
}

int wt_fleet_decouple(wt_fleet *f, const wt_real *poses, unsigned flags, int *m_out, int *coils, wt_real *K,
                      wt_real *K_pinv, int *groups, int *which)
{
    int N, n, w, M, a, b, k, s, r, g, c, col = 0, status = WT_OK;
    wt_real Kpk[6 * WT_MAX_COILS], Kk[6 * WT_MAX_COILS];
    if (f == NULL || poses == NULL || m_out == NULL || coils == NULL || K == NULL || K_pinv == NULL ||
        groups == NULL || which == NULL || (flags & ~WT_CLAMP) != 0u)
        return WT_ERR_ARGUMENT;
    N = f->n;
    n = f->nc;
    w = f->w;
    M = N * n;
    *which = -1;
    for (a = 0; a < N; a++)
        for (k = 0; k < 6; k++)
            if (!isfinite(poses[6 * a + k])) {
                *which = a;
                return WT_ERR_NONFINITE;
            }
    for (a = 0; a < N; a++)      /* separation, as runtime/kernels/fleet.py check_separation */
        for (b = a + 1; b < N; b++) {
            double dx = (double)poses[6 * a] - (double)poses[6 * b], dy = (double)poses[6 * a + 1] - (double)poses[6 * b + 1];
            double ca[4][2], cb[4][2];
            if (sqrt(dx * dx + dy * dy) > f->radius + f->radius + f->clearance)
                continue;
            fleet_corners(f->bounds, poses + 6 * a, ca);
            fleet_corners(f->bounds, poses + 6 * b, cb);
            *which = a;
            if (!fleet_separated(ca, cb))
                return WT_ERR_OVERLAP;
            if (fleet_gap(ca, cb) < f->clearance)
                return WT_ERR_CLEARANCE;
        }
    for (k = 0; k < N; k++) {    /* each mover's K by the table */
        int moved = 0;
        int st = decouple(f->t, poses + 6 * k, (flags & WT_CLAMP) != 0u, f->coils + k * w, Kpk, NULL, &moved);
        if (st != WT_OK) {
            *which = k;
            return st;
        }
        for (r = 0; r < 6; r++)
            for (s = 0; s < n; s++)
                f->K[(k * 6 + r) * w + s] = Kpk[r * n + s];
    }
    if (w > n)                   /* each mover's columns of the others' coils within its reach */
        for (k = 0; k < N; k++) {
            int st = fleet_links(f, poses + 6 * k, (flags & WT_CLAMP) != 0u, k);
            if (st != WT_OK) {
                *which = k;
                return st;
            }
        }
    /* join_movers: the groups first; a mover alone gets its own K+ (a joint group's is the join's) */
    for (k = 0; k < N; k++)
        f->parent[k] = k;
    for (k = 0; k < N; k++)
        for (s = 0; s < w; s++) {
            int o;
            c = f->coils[k * w + s];
            if (c < 0)
                continue;
            o = f->owner[c];
            if (o < 0) {
                f->owner[c] = k;
            } else {
                int ra = fleet_root(f->parent, o), rb = fleet_root(f->parent, k);
                if (ra != rb) {
                    if (ra < rb)
                        f->parent[rb] = ra;
                    else
                        f->parent[ra] = rb;
                }
            }
        }
    for (k = 0; k < N; k++)
        groups[k] = fleet_root(f->parent, k);
    for (k = 0; k < N; k++) {
        int alone = 1, st;
        for (a = 0; a < N; a++)
            alone = alone && (a == k || groups[a] != groups[k]);
        if (!alone)
            continue;
        for (r = 0; r < 6; r++)
            for (s = 0; s < n; s++)
                Kk[r * n + s] = f->K[(k * 6 + r) * w + s];
        st = pinv_rows(Kk, n, f->t->ip, Kpk);
        if (st != WT_OK) {
            for (a = 0; a < N; a++)     /* the scratch back to -1 */
                for (s = 0; s < w; s++)
                    if (f->coils[a * w + s] >= 0)
                        f->owner[f->coils[a * w + s]] = -1;
            *which = k;
            return st;
        }
        for (r = 0; r < 6; r++)
            for (s = 0; s < n; s++)
                f->KpT[(k * 6 + r) * w + s] = Kpk[s * 6 + r];
    }
    for (a = 0; a < 6 * N; a++)
        for (b = 0; b < M; b++)
            K[a * M + b] = WT_C(0.0);
    for (b = 0; b < M; b++)
        for (a = 0; a < 6 * N; a++)
            K_pinv[b * 6 * N + a] = WT_C(0.0);
    for (g = 0; g < N && status == WT_OK; g++) {
        int members = 0, lo, hi, c0, m, R, rr, t_;
        wt_real *A, *D, *L, gmax, acc, d, fac;
        if (groups[g] != g)
            continue;
        for (k = g; k < N; k++)
            members += groups[k] == g;
        if (members == 1) {
            for (s = 0; s < w; s++) {
                c = f->coils[g * w + s];
                if (c < 0)
                    continue;
                coils[col] = c;
                for (r = 0; r < 6; r++) {
                    K[(6 * g + r) * M + col] = f->K[(g * 6 + r) * w + s];
                    K_pinv[col * 6 * N + 6 * g + r] = f->KpT[(g * 6 + r) * w + s];
                }
                col++;
            }
            continue;
        }
        lo = f->t->n_stator;
        hi = -1;
        for (k = g; k < N; k++) {
            if (groups[k] != g)
                continue;
            for (s = 0; s < w; s++) {
                c = f->coils[k * w + s];
                if (c >= 0) {
                    lo = c < lo ? c : lo;
                    hi = c > hi ? c : hi;
                }
            }
        }
        c0 = col;
        for (c = lo; c <= hi; c++) {
            int o = f->owner[c];
            if (o >= 0 && groups[o] == g) {
                f->colof[c] = col;
                coils[col] = c;
                col++;
            }
        }
        m = col - c0;
        R = 0;
        for (k = g; k < N; k++) {
            if (groups[k] != g)
                continue;
            for (s = 0; s < w; s++) {
                c = f->coils[k * w + s];
                if (c >= 0)
                    for (r = 0; r < 6; r++)
                        K[(6 * k + r) * M + f->colof[c]] = f->K[(k * 6 + r) * w + s];
            }
            for (r = 0; r < 6; r++)
                R += f->rows[r];
        }
        A = f->work;
        D = A + R * m;
        L = D + R;
        rr = 0;
        for (k = g; k < N; k++) {
            if (groups[k] != g)
                continue;
            for (r = 0; r < 6; r++) {
                int j;
                if (!f->rows[r])
                    continue;
                acc = WT_C(0.0);
                for (j = 0; j < m; j++) {
                    wt_real v = K[(6 * k + r) * M + c0 + j];
                    A[rr * m + j] = v;
                    acc += v * v;
                }
                d = acc > WT_C(0.0) ? WT_C(1.0) / wt_sqrt(acc) : WT_C(1.0);
                D[rr] = d;
                for (j = 0; j < m; j++)
                    A[rr * m + j] *= d;
                rr++;
            }
        }
        gmax = WT_C(0.0);
        for (a = 0; a < R; a++) {
            for (b = 0; b <= a; b++) {   /* four partial sums per entry (runtime/kernels/fleet.py's order) */
                int j = 0;
                wt_real s0 = WT_C(0.0), s1 = WT_C(0.0), s2 = WT_C(0.0), s3 = WT_C(0.0);
                for (; j + 4 <= m; j += 4) {
                    s0 += A[a * m + j] * A[b * m + j];
                    s1 += A[a * m + j + 1] * A[b * m + j + 1];
                    s2 += A[a * m + j + 2] * A[b * m + j + 2];
                    s3 += A[a * m + j + 3] * A[b * m + j + 3];
                }
                for (; j < m; j++)
                    s0 += A[a * m + j] * A[b * m + j];
                L[a * R + b] = (s0 + s1) + (s2 + s3);
            }
            gmax = L[a * R + a] > gmax ? L[a * R + a] : gmax;
        }
        for (a = 0; a < R; a++) {
            acc = L[a * R + a];
            for (t_ = 0; t_ < a; t_++)
                acc -= L[a * R + t_] * L[a * R + t_];
            if (!(acc > WT_FLEET_PIVOT * gmax)) {
                status = WT_ERR_SINGULAR;
                *which = g;
                break;
            }
            d = wt_sqrt(acc);
            L[a * R + a] = d;
            for (b = a + 1; b < R; b++) {
                acc = L[b * R + a];
                for (t_ = 0; t_ < a; t_++)
                    acc -= L[b * R + t_] * L[a * R + t_];
                L[b * R + a] = acc / d;
            }
        }
        if (status != WT_OK)
            break;
        for (a = 0; a < R; a++) {
            int j;
            for (t_ = 0; t_ < a; t_++) {
                fac = L[a * R + t_];
                for (j = 0; j < m; j++)
                    A[a * m + j] -= fac * A[t_ * m + j];
            }
            fac = WT_C(1.0) / L[a * R + a];
            for (j = 0; j < m; j++)
                A[a * m + j] *= fac;
        }
        for (a = R - 1; a >= 0; a--) {
            int j;
            for (t_ = a + 1; t_ < R; t_++) {
                fac = L[t_ * R + a];
                for (j = 0; j < m; j++)
                    A[a * m + j] -= fac * A[t_ * m + j];
            }
            fac = WT_C(1.0) / L[a * R + a];
            for (j = 0; j < m; j++)
                A[a * m + j] *= fac;
        }
        rr = 0;
        for (k = g; k < N; k++) {
            if (groups[k] != g)
                continue;
            for (r = 0; r < 6; r++) {
                int j;
                if (!f->rows[r])
                    continue;
                for (j = 0; j < m; j++)
                    K_pinv[(c0 + j) * 6 * N + 6 * k + r] = A[rr * m + j] * D[rr];
                rr++;
            }
        }
    }
    for (k = 0; k < N; k++)
        for (s = 0; s < w; s++) {
            c = f->coils[k * w + s];
            if (c >= 0)
                f->owner[c] = f->colof[c] = -1;
        }
    *m_out = col;
    return status;
}
