/* Geometric consistency of one reference depth map against its source views: fusion's per-pixel inner loop.
 *
 * The Python side (ramvsnet/pointcloud/native_fusion.py) owns every check, layout and matrix; this file only
 * computes. It is the arithmetic of the torch path (ramvsnet/pointcloud/consistency.py and levels.py), written per
 * row (each source in turn over the row, then the levels per pixel), so that no (S, M) intermediate beyond one
 * row is ever materialised:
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
 * rel). Outputs: mask (H, W) uint8 and fused depth (H, W) float32, written for every pixel, and optionally the kept
 * pixels lifted to world points (float32) with their colours, compacted in row-major order. One call is one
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
    /* optional (points NULL: none): the kept pixels as world points and their colours, in row-major order */
    const unsigned char *image;  /* (H, W, 3) RGB */
    const double *to_world;      /* 12: A = R^T K^-1 row-major, then c = -R^T t: X = d A (u, v, 1) + c */
    float *points;               /* (H * W, 3) room for every pixel; the first `kept` rows are written */
    unsigned char *colors;       /* (H * W, 3) */
    Py_ssize_t kept;
} CheckJob;

/* The bilinear sample of `map` at (x, y); 0 (and *ok = 0) when a neighbour with a non-zero weight is outside the
 * image or has no depth. Inside means x in [0, W - 1] and y in [0, H - 1] (a neighbour beyond the last column or
 * row then has weight 0). */
static inline float sample(const float *map, int H, int W, float x, float y, int *ok) {
    if (!(x >= 0.f && x <= (float)(W - 1) && y >= 0.f && y <= (float)(H - 1))) { *ok = 0; return 0.f; }  /* NaN */
    const int x0 = (int)x, y0 = (int)y;  /* floor: both are >= 0 */
    const float ax = x - (float)x0, ay = y - (float)y0;
    const float *row = map + (size_t)y0 * W + x0;
    const float v00 = row[0];
    if (!(v00 > 0.f) && (1.f - ax) * (1.f - ay) != 0.f) { *ok = 0; return 0.f; }
    float value = (1.f - ax) * (1.f - ay) * v00;
    if (ax != 0.f) {
        const float v01 = row[1];
        if (!(v01 > 0.f) && ax * (1.f - ay) != 0.f) { *ok = 0; return 0.f; }
        value += ax * (1.f - ay) * v01;
    }
    if (ay != 0.f) {
        const float v10 = row[W];
        if (!(v10 > 0.f) && (1.f - ax) * ay != 0.f) { *ok = 0; return 0.f; }
        value += (1.f - ax) * ay * v10;
        if (ax != 0.f) {
            const float v11 = row[W + 1];
            if (!(v11 > 0.f)) { *ok = 0; return 0.f; }
            value += ax * ay * v11;
        }
    }
    return value;
}

/* One row of reference pixels through source i (geometry g, float): squared reprojection error, relative depth
 * difference and reprojected depth per pixel, valid[u] = 0 where the round trip does not exist. A row and one
 * source at a time, so the source map is read along one smooth curve (cache) rather than 10 maps at once. */
static void row_through_source(const CheckJob *job, int v, const float *g, const float *src, float *error2,
                               float *rel, float *back_depth, unsigned char *valid) {
    const int H = job->H, W = job->W;
    const float *depth = job->depth + (size_t)v * W, *conf = job->conf + (size_t)v * W;
    const float min_conf = (float)job->min_conf, fv = (float)v;
    for (int u = 0; u < W; ++u) {
        valid[u] = 0;
        const float d = depth[u];
        if (!(conf[u] >= min_conf && d > 0.f)) continue;
        const float lx = (float)u * d, ly = fv * d;
        const float z = g[6] * lx + g[7] * ly + g[8] * d + g[11];
        if (!(z > (float)EPS)) continue;
        const float inv_z = 1.f / z;
        const float x = (g[0] * lx + g[1] * ly + g[2] * d + g[9]) * inv_z;
        const float y = (g[3] * lx + g[4] * ly + g[5] * d + g[10]) * inv_z;
        int ok = 1;
        const float ds = sample(src, H, W, x, y, &ok);
        if (!ok) continue;
        const float *b = g + 12;
        const float c = ds * (b[6] * x + b[7] * y + b[8]) + b[11];
        if (!(c > (float)EPS)) continue;
        const float inv_c = 1.f / c;
        const float eu = (ds * (b[0] * x + b[1] * y + b[2]) + b[9]) * inv_c - (float)u;
        const float ev = (ds * (b[3] * x + b[4] * y + b[5]) + b[10]) * inv_c - fv;
        error2[u] = eu * eu + ev * ev;
        rel[u] = fabsf(c / d - 1.f);
        back_depth[u] = c;
        valid[u] = 1;
    }
}

static int check_rows(CheckJob *job) {
    const int H = job->H, W = job->W, S = job->S, L = job->L;
    float geometry[24 * MAX_SOURCES];
    double px2[MAX_LEVELS];
    for (int k = 0; k < 24 * S; ++k) geometry[k] = (float)job->geometry[k];
    for (int l = 0; l < L; ++l) px2[l] = job->levels[3 * l + 1] * job->levels[3 * l + 1];
    const size_t n = (size_t)(S > 0 ? S : 1) * W;
    float *error2 = malloc(sizeof(float) * n), *rel = malloc(sizeof(float) * n), *back = malloc(sizeof(float) * n);
    unsigned char *valid = malloc(n);
    if (!error2 || !rel || !back || !valid) { free(error2); free(rel); free(back); free(valid); return -1; }
    for (int v = 0; v < H; ++v) {
        for (int i = 0; i < S; ++i)
            row_through_source(job, v, geometry + 24 * i, job->src[i], error2 + (size_t)i * W, rel + (size_t)i * W,
                               back + (size_t)i * W, valid + (size_t)i * W);
        const float *depth = job->depth + (size_t)v * W, *conf = job->conf + (size_t)v * W;
        for (int u = 0; u < W; ++u) {
            const size_t p = (size_t)v * W + u;
            job->mask[p] = 0;
            job->fused[p] = 0.f;
            const double d = depth[u];
            if (!(conf[u] >= job->min_conf && d > 0.0)) continue;
            for (int l = 0; l < L; ++l) {
                const double *level = job->levels + 3 * (size_t)l;
                int count = 0;
                double total = d;
                for (int i = 0; i < S; ++i) {
                    const size_t k = (size_t)i * W + u;
                    if (valid[k] && error2[k] < px2[l] && rel[k] < level[2]) {
                        ++count;
                        total += back[k];
                    }
                }
                if (count >= level[0]) {
                    const float fused = (float)(total / (count + 1));
                    job->mask[p] = 1;
                    job->fused[p] = fused;
                    if (job->points) {
                        const double *a = job->to_world, df = fused;
                        float *point = job->points + 3 * (size_t)job->kept;
                        for (int r = 0; r < 3; ++r)
                            point[r] = (float)(df * (a[3 * r] * u + a[3 * r + 1] * v + a[3 * r + 2]) + a[9 + r]);
                        const unsigned char *rgb = job->image + 3 * p;
                        unsigned char *color = job->colors + 3 * (size_t)job->kept;
                        color[0] = rgb[0]; color[1] = rgb[1]; color[2] = rgb[2];
                        ++job->kept;
                    }
                    break;
                }
            }
        }
    }
    free(error2); free(rel); free(back); free(valid);
    return 0;
}

static void *address(PyObject *value) {
    return PyLong_AsVoidPtr(value);
}

/* check_view(depth, conf, sources (tuple of addresses), geometry, levels, L, mask, fused, H, W, min_conf,
 *            image, to_world, points, colors) -> the number of kept pixels (points written when points != 0) */
static PyObject *check_view(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *depth, *conf, *sources, *geometry, *levels, *mask, *fused, *image, *to_world, *points, *colors;
    CheckJob job;
    if (!PyArg_ParseTuple(args, "OOOOOiOOiidOOOO", &depth, &conf, &sources, &geometry, &levels, &job.L, &mask,
                          &fused, &job.H, &job.W, &job.min_conf, &image, &to_world, &points, &colors))
        return NULL;
    job.image = address(image);
    job.to_world = address(to_world);
    job.points = address(points);
    job.colors = address(colors);
    job.kept = 0;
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
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = check_rows(&job);
    Py_END_ALLOW_THREADS
    if (status < 0) return PyErr_NoMemory();
    return PyLong_FromSsize_t(job.kept);
}

static PyMethodDef methods[] = {
    {"check_view", check_view, METH_VARARGS, "Mask and fused depth of one reference view (see the file header)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_consistency",
                                    "Fusion's geometric consistency check, per pixel.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__consistency(void) { return PyModule_Create(&module); }
