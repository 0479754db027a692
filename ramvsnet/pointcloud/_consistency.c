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
 * image or has no depth. */
static inline double sample(const float *map, int H, int W, double x, double y, int *ok) {
    const double fx0 = floor(x), fy0 = floor(y);
    if (!(fx0 >= -1.0 && fx0 <= W && fy0 >= -1.0 && fy0 <= H)) { *ok = 0; return 0.0; }  /* also NaN */
    const int x0 = (int)fx0, y0 = (int)fy0;
    const double ax = x - fx0, ay = y - fy0;
    const double wx[2] = {1.0 - ax, ax}, wy[2] = {1.0 - ay, ay};
    double value = 0.0;
    for (int j = 0; j < 2; ++j) {
        if (wy[j] == 0.0) continue;
        const int yy = y0 + j;
        for (int i = 0; i < 2; ++i) {
            if (wx[i] == 0.0) continue;
            const int xx = x0 + i;
            if (xx < 0 || xx >= W || yy < 0 || yy >= H) { *ok = 0; return 0.0; }
            const float v = map[(size_t)yy * W + xx];
            if (!(v > 0.f)) { *ok = 0; return 0.0; }
            value += wx[i] * wy[j] * v;
        }
    }
    return value;
}

static void check_rows(const CheckJob *job) {
    const int H = job->H, W = job->W, S = job->S, L = job->L;
    double error[MAX_SOURCES], rel[MAX_SOURCES], back_depth[MAX_SOURCES];
    unsigned char valid[MAX_SOURCES];
    for (int v = 0; v < H; ++v) {
        for (int u = 0; u < W; ++u) {
            const size_t p = (size_t)v * W + u;
            const double d = job->depth[p];
            job->mask[p] = 0;
            job->fused[p] = 0.f;
            if (!(job->conf[p] >= job->min_conf && d > 0.0)) continue;
            const double lx = u * d, ly = v * d;
            for (int i = 0; i < S; ++i) {
                const double *g = job->geometry + 24 * (size_t)i;
                valid[i] = 0;
                const double z = g[6] * lx + g[7] * ly + g[8] * d + g[11];
                if (!(z > EPS)) continue;
                const double x = (g[0] * lx + g[1] * ly + g[2] * d + g[9]) / z;
                const double y = (g[3] * lx + g[4] * ly + g[5] * d + g[10]) / z;
                int ok = 1;
                const double ds = sample(job->src[i], H, W, x, y, &ok);
                if (!ok) continue;
                const double *b = g + 12;
                const double c = ds * (b[6] * x + b[7] * y + b[8]) + b[11];
                if (!(c > EPS)) continue;
                const double du = ds * (b[0] * x + b[1] * y + b[2]) + b[9];
                const double dv = ds * (b[3] * x + b[4] * y + b[5]) + b[10];
                const double eu = du / c - u, ev = dv / c - v;
                error[i] = sqrt(eu * eu + ev * ev);
                rel[i] = fabs(c / d - 1.0);
                back_depth[i] = c;
                valid[i] = 1;
            }
            for (int l = 0; l < L; ++l) {
                const double *level = job->levels + 3 * (size_t)l;
                int count = 0;
                double total = d;
                for (int i = 0; i < S; ++i) {
                    if (valid[i] && error[i] < level[1] && rel[i] < level[2]) {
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
