/* Geometric consistency of one reference depth map against its source views: fusion's per-pixel inner loop.
 *
 * The Python side (ramvsnet/pointcloud/native_fusion.py) owns every check, layout and matrix; this file only
 * computes. It is the arithmetic of the torch path (ramvsnet/pointcloud/consistency.py and levels.py), written per
 * pixel so that no (S, M) intermediate is ever materialised:
 *
 *   photometric  : checked when conf >= min_conf and d > 0 (d = the reference depth at pixel (u, v))
 *   for source i : (x, y, z) = F_i (u d, v d, d)^T + f_i        (F_i = K_i R_ri K_ref^-1, f_i = K_i t_ri)
 *                  valid    = z > eps, and every bilinear neighbour of (x / z, y / z) with a non-zero weight lies
 *                             inside the source image and has depth > 0 (the torch path's -1e10 frame)
 *                  d_i      = the bilinear sample of source i's depth there
 *                  (a, b, c) = d_i B_i (x / z, y / z, 1)^T + g_i  (B_i = K_ref R_ir K_i^-1, g_i = K_ref t_ir)
 *                  valid   &= c > eps;  error = |(a / c, b / c) - (u, v)|;  rel = |c / d - 1|;  depth_i = c
 *   levels       : the first level (tight to loose) that at least min_views sources pass (valid, error < px,
 *                  rel < rel_max) keeps the pixel; its fused depth is (d + sum of their depth_i) / (1 + their count)
 *
 * Layouts: depth and confidence (H, W) float32; each source depth (H, W) float32 (every view of a run has one
 * size); geometry 24 float64 per source (F row-major, f, B row-major, g); levels (L, 3) float64 (min_views, px,
 * rel). Outputs: mask (H, W) uint8 and fused depth (H, W) float32, written for every pixel. One call is one
 * reference view; calls for different views may run in parallel threads (the GIL is released).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define MAX_SOURCES 64
#define MAX_LEVELS 64
#define EPS 1e-6

typedef struct {
    const float *depth, *conf;
    const float *src[MAX_SOURCES];
    const double *geometry, *levels;
    unsigned char *mask;
    float *fused;
    int H, W, S, L;
    double min_conf;
} CheckJob;

/* The bilinear sample of `map` at (x, y); 0 (and *ok = 0) when a neighbour with a non-zero weight is outside the
 * image or has no depth. Inside means x in [0, W - 1] and y in [0, H - 1] (a neighbour beyond the last column or
 * row then has weight 0). */
static inline double sample(const float *map, int H, int W, double x, double y, int *ok) {
    if (!(x >= 0.0 && x <= W - 1 && y >= 0.0 && y <= H - 1)) { *ok = 0; return 0.0; }  /* also NaN */
    const int x0 = (int)x, y0 = (int)y;  /* floor: both are >= 0 */
    const double ax = x - x0, ay = y - y0;
    const float *row = map + (size_t)y0 * W + x0;
    const float v00 = row[0];
    if (!(v00 > 0.f) && (1.0 - ax) * (1.0 - ay) != 0.0) { *ok = 0; return 0.0; }
    double value = (1.0 - ax) * (1.0 - ay) * v00;
    if (ax != 0.0) {
        const float v01 = row[1];
        if (!(v01 > 0.f) && ax * (1.0 - ay) != 0.0) { *ok = 0; return 0.0; }
        value += ax * (1.0 - ay) * v01;
    }
    if (ay != 0.0) {
        const float v10 = row[W];
        if (!(v10 > 0.f) && (1.0 - ax) * ay != 0.0) { *ok = 0; return 0.0; }
        value += (1.0 - ax) * ay * v10;
        if (ax != 0.0) {
            const float v11 = row[W + 1];
            if (!(v11 > 0.f)) { *ok = 0; return 0.0; }
            value += ax * ay * v11;
        }
    }
    return value;
}

static void check_rows(const CheckJob *job) {
    const int H = job->H, W = job->W, S = job->S, L = job->L;
    double error2[MAX_SOURCES], rel[MAX_SOURCES], back_depth[MAX_SOURCES];
    double px2[MAX_LEVELS];
    unsigned char valid[MAX_SOURCES];
    for (int l = 0; l < L; ++l) px2[l] = job->levels[3 * l + 1] * job->levels[3 * l + 1];
    for (int v = 0; v < H; ++v) {
        for (int u = 0; u < W; ++u) {
            const size_t p = (size_t)v * W + u;
            const double d = job->depth[p];
            job->mask[p] = 0;
            job->fused[p] = 0.f;
            if (!(job->conf[p] >= job->min_conf && d > 0.0)) continue;
            const double inv_d = 1.0 / d;
            const double lx = u * d, ly = v * d;
            for (int i = 0; i < S; ++i) {
                const double *g = job->geometry + 24 * (size_t)i;
                valid[i] = 0;
                const double z = g[6] * lx + g[7] * ly + g[8] * d + g[11];
                if (!(z > EPS)) continue;
                const double inv_z = 1.0 / z;
                const double x = (g[0] * lx + g[1] * ly + g[2] * d + g[9]) * inv_z;
                const double y = (g[3] * lx + g[4] * ly + g[5] * d + g[10]) * inv_z;
                int ok = 1;
                const double ds = sample(job->src[i], H, W, x, y, &ok);
                if (!ok) continue;
                const double *b = g + 12;
                const double c = ds * (b[6] * x + b[7] * y + b[8]) + b[11];
                if (!(c > EPS)) continue;
                const double inv_c = 1.0 / c;
                const double eu = (ds * (b[0] * x + b[1] * y + b[2]) + b[9]) * inv_c - u;
                const double ev = (ds * (b[3] * x + b[4] * y + b[5]) + b[10]) * inv_c - v;
                error2[i] = eu * eu + ev * ev;
                rel[i] = fabs(c * inv_d - 1.0);
                back_depth[i] = c;
                valid[i] = 1;
            }
            for (int l = 0; l < L; ++l) {
                const double *level = job->levels + 3 * (size_t)l;
                int count = 0;
                double total = d;
                for (int i = 0; i < S; ++i) {
                    if (valid[i] && error2[i] < px2[l] && rel[i] < level[2]) {
                        ++count;
                        total += back_depth[i];
                    }
                }
                if (count >= level[0]) {
                    job->mask[p] = 1;
                    job->fused[p] = (float)(total / (count + 1));
                    break;
                }
            }
        }
    }
}

static void *address(PyObject *value) {
    return PyLong_AsVoidPtr(value);
}

/* check_view(depth, conf, sources (tuple of addresses), geometry, levels, L, mask, fused, H, W, min_conf) */
static PyObject *check_view(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *depth, *conf, *sources, *geometry, *levels, *mask, *fused;
    CheckJob job;
    if (!PyArg_ParseTuple(args, "OOOOOiOOiid", &depth, &conf, &sources, &geometry, &levels, &job.L, &mask, &fused,
                          &job.H, &job.W, &job.min_conf))
        return NULL;
    if (!PyTuple_Check(sources)) { PyErr_SetString(PyExc_TypeError, "sources must be a tuple of addresses"); return NULL; }
    job.S = (int)PyTuple_GET_SIZE(sources);
    if (job.S > MAX_SOURCES) { PyErr_SetString(PyExc_ValueError, "at most 64 source views"); return NULL; }
    if (job.L < 1 || job.L > MAX_LEVELS) { PyErr_SetString(PyExc_ValueError, "1..64 levels"); return NULL; }
    if (job.H < 1 || job.W < 1) { PyErr_SetString(PyExc_ValueError, "empty depth map"); return NULL; }
    job.depth = address(depth);
    job.conf = address(conf);
    job.geometry = address(geometry);
    job.levels = address(levels);
    job.mask = address(mask);
    job.fused = address(fused);
    for (int i = 0; i < job.S; ++i) job.src[i] = address(PyTuple_GET_ITEM(sources, i));
    if (PyErr_Occurred()) return NULL;
    Py_BEGIN_ALLOW_THREADS
    check_rows(&job);
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"check_view", check_view, METH_VARARGS, "Mask and fused depth of one reference view (see the file header)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_consistency",
                                    "Fusion's geometric consistency check, per pixel.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__consistency(void) { return PyModule_Create(&module); }
