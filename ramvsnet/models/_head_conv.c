/* The heads' 3x3x3 convolution (zero padding 1, stride 1) for CPU float32 inference, with one or two outputs.
 *
 * oneDNN runs a conv with one or two output channels at about a fifth of this CPU's FMA rate: its kernels block the
 * output channels by 8 (AVX2) or 16 (AVX-512), so most of each vector is padding. Here the input channels fill the
 * vectors instead: the trunk is channels-last-3d, (D, H, W, C) with C a multiple of 8, so one voxel's channels are
 * C/8 vectors and each tap is one fused multiply-add per output and channel block.
 *
 *   out[o, d, y, x] = bias[o] + sum over taps (dz, dy, dx) in {-1, 0, 1}^3 inside the volume, channels c:
 *                     in[d + dz, y + dy, x + dx, c] * weight[o, c, dz + 1, dy + 1, dx + 1]
 *
 * Loop order: per block of 64 pixels of an output row (d, y), the nine input rows (dz, dy) are visited in turn;
 * for each, the 3 x-taps' weights stay in registers while x runs along the block, adding into per-pixel accumulators
 * (one vector per output and channel block). After the nine rows, the accumulators' lanes are summed, eight pixels at a time by shuffles,
 * and the bias is added. The Python side (ramvsnet/models/head_conv.py) owns the checks and layouts; one call
 * computes output planes [d0, d1) of one batch item, and calls on disjoint ranges may run in parallel threads (the
 * GIL is released).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>
#include <string.h>

#include "_vectors.h"

#define MAX_BLOCKS 8 /* channel blocks of 8: at most 64 input channels */
#define MAX_OUT 2

typedef struct {
    const float *in;     /* (D, H, W, C) */
    const float *weight; /* (27, O, C): tap (dz, dy, dx) row-major, then output, then channel */
    const float *bias;   /* (O,) */
    float *out;          /* (O, D, H, W) */
    int D, H, W, C, O, d0, d1;
} HeadJob;

static inline __attribute__((always_inline)) v8f load8(const float *p) {
    v8f v;
    memcpy(&v, p, sizeof v);
    return v;
}

/* The lane sums of eight vectors: result lane i = sum of a[i]'s lanes. */
static inline __attribute__((always_inline)) v8f sum8(const v8f *a) {
    const v8i even = {0, 8, 2, 10, 4, 12, 6, 14}, odd = {1, 9, 3, 11, 5, 13, 7, 15};
    const v8i lo2 = {0, 1, 8, 9, 4, 5, 12, 13}, hi2 = {2, 3, 10, 11, 6, 7, 14, 15};
    const v8i lo4 = {0, 1, 2, 3, 8, 9, 10, 11}, hi4 = {4, 5, 6, 7, 12, 13, 14, 15};
    v8f s[4], q[2];
    for (int k = 0; k < 4; ++k) s[k] = SHUFFLE2(a[2 * k], a[2 * k + 1], even) + SHUFFLE2(a[2 * k], a[2 * k + 1], odd);
    for (int k = 0; k < 2; ++k) q[k] = SHUFFLE2(s[2 * k], s[2 * k + 1], lo2) + SHUFFLE2(s[2 * k], s[2 * k + 1], hi2);
    /* q[0] = [a0 a1 a2 a3 | a0 a1 a2 a3] partial sums (low and high halves), q[1] the same for a4..a7 */
    return SHUFFLE2(q[0], q[1], lo4) + SHUFFLE2(q[0], q[1], hi4);
}

static inline __attribute__((always_inline)) float lanes(v8f v) {
    float s = 0.f;
    for (int i = 0; i < 8; ++i) s += v[i];
    return s;
}

/* Adds one input row's three x-taps into the accumulators of pixels [x0, x1), acc[((x - x0) * O + o) * CB + b]
 * (O is a compile-time constant after inlining). w: the row's weights, (3, O, C); W: the row's length. */
static inline __attribute__((always_inline)) void add_row(v8f *restrict acc, const float *restrict row,
                                                        const float *restrict w, int x0, int x1, int W, int C,
                                                        const int O) {
    const int CB = C / 8;
    for (int b = 0; b < CB; ++b) {
        v8f k[3][MAX_OUT];
        for (int t = 0; t < 3; ++t)
            for (int o = 0; o < O; ++o) k[t][o] = load8(w + ((size_t)t * O + o) * C + 8 * b);
        const v8f zero = {0};
        v8f left = x0 > 0 ? load8(row + (size_t)(x0 - 1) * C + 8 * b) : zero;
        v8f centre = load8(row + (size_t)x0 * C + 8 * b);
        const int inner = x1 < W ? x1 : W - 1; /* pixels before it have a right neighbour */
        int x = x0;
#pragma GCC unroll 4
        for (; x < inner; ++x) {
            const v8f right = load8(row + (size_t)(x + 1) * C + 8 * b);
            v8f *a = acc + (size_t)(x - x0) * O * CB + b;
            for (int o = 0; o < O; ++o) a[o * CB] = ((a[o * CB] + left * k[0][o]) + centre * k[1][o]) + right * k[2][o];
            left = centre;
            centre = right;
        }
        if (x < x1) { /* x = W - 1: no right neighbour */
            v8f *a = acc + (size_t)(x - x0) * O * CB + b;
            for (int o = 0; o < O; ++o) a[o * CB] += left * k[0][o] + centre * k[1][o];
        }
    }
}

/* Pixels per block of a row: the block's accumulators (at most 64 * 2 * 8 vectors, 32 KB) stay in L1/L2 while the
 * nine input rows stream past. */
#define X_BLOCK 64

static inline __attribute__((always_inline)) int head_planes_o(const HeadJob *job, const int O, const int C) {
    const int D = job->D, H = job->H, W = job->W, CB = C / 8;
    const size_t row_len = (size_t)W * C, plane = (size_t)H * W;
    const size_t acc_bytes = (size_t)X_BLOCK * O * CB * sizeof(v8f);
    v8f *acc = aligned_alloc(32, acc_bytes);
    if (!acc) return -1;
    for (int d = job->d0; d < job->d1; ++d) {
        for (int y = 0; y < H; ++y) {
            for (int x0 = 0; x0 < W; x0 += X_BLOCK) {
                const int x1 = x0 + X_BLOCK < W ? x0 + X_BLOCK : W, n = x1 - x0;
                memset(acc, 0, (size_t)n * O * CB * sizeof(v8f));
                for (int dz = 0; dz < 3; ++dz) {
                    const int z = d + dz - 1;
                    if (z < 0 || z >= D) continue;
                    for (int dy = 0; dy < 3; ++dy) {
                        const int yy = y + dy - 1;
                        if (yy < 0 || yy >= H) continue;
                        const float *row = job->in + ((size_t)z * H + yy) * row_len;
                        add_row(acc, row, job->weight + (size_t)(dz * 3 + dy) * 3 * O * C, x0, x1, W, C, O);
                    }
                }
                for (int o = 0; o < O; ++o) {
                    float *dst = job->out + ((size_t)o * D + d) * plane + (size_t)y * W + x0;
                    const float bias = job->bias[o];
                    int i = 0;
                    for (; i + 8 <= n; i += 8) {
                        v8f v[8];
                        for (int j = 0; j < 8; ++j) {
                            const v8f *a = acc + ((size_t)(i + j) * O + o) * CB;
                            v[j] = a[0];
                            for (int b = 1; b < CB; ++b) v[j] += a[b];
                        }
                        const v8f sums = sum8(v) + bias;
                        memcpy(dst + i, &sums, sizeof sums);
                    }
                    for (; i < n; ++i) {
                        const v8f *a = acc + ((size_t)i * O + o) * CB;
                        v8f v = a[0];
                        for (int b = 1; b < CB; ++b) v += a[b];
                        dst[i] = lanes(v) + bias;
                    }
                }
            }
        }
    }
    free(acc);
    return 0;
}

/* Specialised for 8 channels (the paper's trunk) so that the channel-block loops vanish; any other multiple of 8
 * takes the general loops. */
WIDE_VECTORS static int head_planes(const HeadJob *job) {
    if (job->C == 8) return job->O == 1 ? head_planes_o(job, 1, 8) : head_planes_o(job, 2, 8);
    return job->O == 1 ? head_planes_o(job, 1, job->C) : head_planes_o(job, 2, job->C);
}

/* conv(in, weight, bias, out, D, H, W, C, O, d0, d1), addresses as ints */
static PyObject *conv(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *in, *weight, *bias, *out;
    HeadJob job;
    if (!PyArg_ParseTuple(args, "OOOOiiiiiii", &in, &weight, &bias, &out, &job.D, &job.H, &job.W, &job.C, &job.O,
                          &job.d0, &job.d1))
        return NULL;
    if (job.C < 8 || job.C % 8 || job.C > 8 * MAX_BLOCKS) { PyErr_SetString(PyExc_ValueError, "8..64 channels, a multiple of 8"); return NULL; }
    if (job.O < 1 || job.O > MAX_OUT) { PyErr_SetString(PyExc_ValueError, "1 or 2 outputs"); return NULL; }
    if (job.D < 1 || job.H < 1 || job.W < 1 || job.d0 < 0 || job.d1 > job.D || job.d0 > job.d1) {
        PyErr_SetString(PyExc_ValueError, "bad volume size or plane range");
        return NULL;
    }
    job.in = PyLong_AsVoidPtr(in);
    job.weight = PyLong_AsVoidPtr(weight);
    job.bias = PyLong_AsVoidPtr(bias);
    job.out = PyLong_AsVoidPtr(out);
    if (PyErr_Occurred()) return NULL;
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = head_planes(&job);
    Py_END_ALLOW_THREADS
    if (status < 0) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"conv", conv, METH_VARARGS, "The heads' 3x3x3 conv of planes [d0, d1) of one batch item (see the file header)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_head_conv", "The heads' 3x3x3 conv for CPU inference.",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__head_conv(void) { return PyModule_Create(&module); }
