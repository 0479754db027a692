/* Fused plane-sweep cost volumes for CPU inference: warp, bilinear sampling and aggregation in one pass.
 *
 * The Python side (ramvsnet/models/fused_cost.py) owns every check, layout and dtype decision; this file only
 * computes. It is the same arithmetic as the reference path (ramvsnet/geometry/warping.py and
 * ramvsnet/models/cost_volume.py), written per voxel so that no warped volume, coordinate array or mask is ever
 * materialised:
 *
 *   for a reference pixel (x, y) and plane depth d, source i:
 *     (px, py, pz) = M_i (x, y, 1)^T * d + o_i          (M_i = K_src R K_ref^-1, o_i = K_src t, float32)
 *     valid        = pz > eps and u = px / pz, v = py / pz inside [-tol, Ws-1+tol] x [-tol, Hs-1+tol]
 *     V_i          = bilinear sample of the source map at (clamp(u), clamp(v)), zero outside (grid_sample,
 *                    align_corners=True, zero padding), exactly 0 where not valid
 *
 *   variance : n = 1 + sum_i valid_i,  var = sum(V^2)/n - (sum(V)/n)^2  (the reference counts), clamped at 0
 *   adaptive : C = sum_i valid_i W_i (V_i - V_0)^2 / N, with
 *              W_i = sigmoid(conv_1x3x3(valid_i * relu(P (V_i - V_0)^2 + p))) * valid_i and the divisor N by the
 *              normalisation (cost_volume.py): max(n, 1) for eq. 3 (n = sum_i valid_i), max(sum_i W_i, 1e-6)
 *              for the weighted mean ("weights"), max(sum_i W_i, n / 2, 1e-6) for "weights_floor"
 *
 * Layouts: every feature map is channels-last float32 (H, W, C); plane depths (D, H, W) float32; the output is
 * (D, H, W, C), float32 or bfloat16 (round to nearest even, as torch converts). One call computes planes
 * [d0, d1) of one batch item; calls on disjoint plane ranges may run in parallel threads (the GIL is released).
 * A row tile passes its reference rows, planes and output only, with row0 its first row in the whole view: the
 * geometry reads the view's own row numbers, so a tile's cost is bit-identical to those rows of the whole cost.
 *
 * Speed without changing a bit: for the shipped channel counts (8, 16, 32) the taps of each source along a
 * reference row are computed 8 pixels per vector op (row_taps; the same float operations lane by lane, no FMA
 * contraction), and a voxel's channels stay in vector registers from the taps to the variance or to the weight
 * net's hidden layer, and from the weighted sum over sources to the mean. Other channel counts take the per-pixel
 * loops. One step does change bits: the weight net's sigmoid runs 8 pixels at a time on a vector exp (exp8,
 * within 1 ulp of expf on [-80, 80]), which tests/models/test_fused_cost.py holds to the reference over the whole
 * logit range.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_vectors.h"

#define MAX_SOURCES 64
#define MAX_CHANNELS 256
#define MAX_HIDDEN 16

typedef struct {
    const float *ref;       /* (H, W, C) */
    const float *src[MAX_SOURCES];  /* each (Hs, Ws, C) */
    const float *geometry;  /* (n_src, 12): M row-major (9), then o (3) */
    const float *planes;    /* (D, H, W) */
    void *out;              /* (D, H, W, C) */
    int out_bf16;
    int n_src, H, W, C, Hs, Ws, D, d0, d1;
    float eps, tol;
    int row0;  /* the reference rows are [row0, row0 + H) of the view the geometry was computed for (row tiles) */
} CostJob;

static inline uint16_t to_bf16(float value) {
    uint32_t bits;
    memcpy(&bits, &value, sizeof bits);
    if ((bits & 0x7f800000u) == 0x7f800000u && (bits & 0x007fffffu)) return (uint16_t)((bits >> 16) | 0x40u);
    bits += 0x7fffu + ((bits >> 16) & 1u);
    return (uint16_t)(bits >> 16);
}

static inline void store(const CostJob *job, size_t offset, const float *values, int c) {
    if (job->out_bf16) {
        uint16_t *dst = (uint16_t *)job->out + offset;
        for (int k = 0; k < c; ++k) dst[k] = to_bf16(values[k]);
    } else {
        memcpy((float *)job->out + offset, values, sizeof(float) * (size_t)c);
    }
}

/* Bilinear taps of source i at reference pixel (x, y), plane depth d: returns 0 where not valid, else fills the
 * four tap pointers (NULL for taps in the zero padding) and weights. */
static inline __attribute__((always_inline)) int taps(const CostJob *job, int i, float x, float y, float depth, const float **p, float *w) {
    const float *g = job->geometry + 12 * i;
    const float ax = g[0] * x + g[1] * y + g[2];
    const float ay = g[3] * x + g[4] * y + g[5];
    const float az = g[6] * x + g[7] * y + g[8];
    const float pz = az * depth + g[11];
    if (!(pz > job->eps)) return 0;
    float u = (ax * depth + g[9]) / pz;
    float v = (ay * depth + g[10]) / pz;
    const float umax = (float)(job->Ws - 1), vmax = (float)(job->Hs - 1);
    if (!(u >= -job->tol && u <= umax + job->tol && v >= -job->tol && v <= vmax + job->tol)) return 0;
    u = u < 0.f ? 0.f : (u > umax ? umax : u);
    v = v < 0.f ? 0.f : (v > vmax ? vmax : v);
    const int x0 = (int)floorf(u), y0 = (int)floorf(v);
    const float fx = u - (float)x0, fy = v - (float)y0;
    const int x1ok = x0 + 1 < job->Ws, y1ok = y0 + 1 < job->Hs;
    const float *base = job->src[i];
    const size_t row = (size_t)job->Ws * job->C;
    const float *p00 = base + (size_t)y0 * row + (size_t)x0 * job->C;
    p[0] = p00;
    p[1] = x1ok ? p00 + job->C : NULL;
    p[2] = y1ok ? p00 + row : NULL;
    p[3] = (x1ok && y1ok) ? p00 + row + job->C : NULL;
    w[0] = (1.f - fx) * (1.f - fy);
    w[1] = fx * (1.f - fy);
    w[2] = (1.f - fx) * fy;
    w[3] = fx * fy;
    return 1;
}

/* The taps of one source along one reference row, for all W pixels at once (8 pixels per vector op): what taps()
 * computes per pixel, lane by lane in the same operations and order, so the taps are bit-identical. The pixel's
 * pointers are formed when it is read (row_tap). */
typedef struct {
    float *w;          /* (4, W): the bilinear weights of each pixel */
    int *x0, *y0;      /* (W,): the top-left tap */
    unsigned char *ok; /* (W,): 1 where valid */
} TapRow;

/* Storage for `rows` TapRows of W pixels (one malloc); NULL when it cannot be allocated. */
static void *tap_rows_alloc(TapRow *rows, int count, int W) {
    const size_t per_row = (size_t)W * (4 * sizeof(float) + 2 * sizeof(int) + 1);
    char *block = malloc(per_row * (size_t)count + 64);
    if (!block) return NULL;
    char *at = block;
    for (int r = 0; r < count; ++r) {
        rows[r].w = (float *)at; at += sizeof(float) * 4 * (size_t)W;
        rows[r].x0 = (int *)at; at += sizeof(int) * (size_t)W;
        rows[r].y0 = (int *)at; at += sizeof(int) * (size_t)W;
        rows[r].ok = (unsigned char *)at; at += (size_t)W;
    }
    return block;
}

static inline __attribute__((always_inline)) v8f select8(v8i mask, v8f yes, v8f no) {
    return (v8f)(((v8i)yes & mask) | ((v8i)no & ~mask));
}

/* The taps of source i for reference row y (its plane depths `depths`, W of them) into t. */
static inline __attribute__((always_inline)) void row_taps(const CostJob *job, int i, int y, const float *depths,
                                                           TapRow *t) {
    const int W = job->W;
    const float *g = job->geometry + 12 * i;
    const float yf = (float)(y + job->row0);
    const float by = g[1] * yf, cy = g[4] * yf, zy = g[7] * yf;
    const float umax = (float)(job->Ws - 1), vmax = (float)(job->Hs - 1);
    const float lo = -job->tol, uhi = umax + job->tol, vhi = vmax + job->tol;
    const v8f lane = {0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f};
    const v8f zero = {0.f}, one = zero + 1.f;
    int x = 0;
    for (; x + 8 <= W; x += 8) {
        const v8f xf = lane + (float)x;  /* exact: x < 2^24 */
        v8f depth;
        memcpy(&depth, depths + x, sizeof depth);
        const v8f ax = g[0] * xf + by + g[2];
        const v8f ay = g[3] * xf + cy + g[5];
        const v8f az = g[6] * xf + zy + g[8];
        const v8f pz = az * depth + g[11];
        v8f u = (ax * depth + g[9]) / pz;
        v8f v = (ay * depth + g[10]) / pz;
        const v8i ok = (pz > job->eps) & (u >= lo) & (u <= uhi) & (v >= lo) & (v <= vhi);
        u = select8(u < zero, zero, select8(u > umax, zero + umax, u));
        v = select8(v < zero, zero, select8(v > vmax, zero + vmax, v));
        const v8i x0 = __builtin_convertvector(u, v8i), y0 = __builtin_convertvector(v, v8i);  /* floor: u, v >= 0 */
        const v8f fx = u - __builtin_convertvector(x0, v8f), fy = v - __builtin_convertvector(y0, v8f);
        const v8f w0 = (one - fx) * (one - fy), w1 = fx * (one - fy), w2 = (one - fx) * fy, w3 = fx * fy;
        memcpy(t->w + x, &w0, sizeof w0);
        memcpy(t->w + W + x, &w1, sizeof w1);
        memcpy(t->w + 2 * (size_t)W + x, &w2, sizeof w2);
        memcpy(t->w + 3 * (size_t)W + x, &w3, sizeof w3);
        memcpy(t->x0 + x, &x0, sizeof x0);
        memcpy(t->y0 + x, &y0, sizeof y0);
        for (int k = 0; k < 8; ++k) t->ok[x + k] = (unsigned char)(ok[k] & 1);  /* masks are 0 or -1 */
    }
    for (; x < W; ++x) {  /* the row's tail, as taps() computes it */
        const float *p[4];
        float w[4];
        t->ok[x] = (unsigned char)taps(job, i, (float)x, yf, depths[x], p, w);
        if (!t->ok[x]) continue;
        const size_t offset = (size_t)(p[0] - job->src[i]);
        const size_t row = (size_t)job->Ws * job->C;
        t->y0[x] = (int)(offset / row);
        t->x0[x] = (int)((offset % row) / (size_t)job->C);
        for (int k = 0; k < 4; ++k) t->w[k * (size_t)W + x] = w[k];
    }
}

/* The taps of pixel x of a TapRow of source i, as taps() returns them. */
static inline __attribute__((always_inline)) int row_tap(const CostJob *job, int i, const TapRow *t, int x,
                                                         const float **p, float *w) {
    if (!t->ok[x]) return 0;
    const int x0 = t->x0[x], y0 = t->y0[x];
    const int x1ok = x0 + 1 < job->Ws, y1ok = y0 + 1 < job->Hs;
    const size_t row = (size_t)job->Ws * job->C;
    const float *p00 = job->src[i] + (size_t)y0 * row + (size_t)x0 * job->C;
    p[0] = p00;
    p[1] = x1ok ? p00 + job->C : NULL;
    p[2] = y1ok ? p00 + row : NULL;
    p[3] = (x1ok && y1ok) ? p00 + row + job->C : NULL;
    const size_t W = (size_t)job->W;
    w[0] = t->w[x];
    w[1] = t->w[W + x];
    w[2] = t->w[2 * W + x];
    w[3] = t->w[3 * W + x];
    return 1;
}

/* The bilinear sum of `blocks` (at most 4) blocks of 8 channels into acc, in registers once inlined with a constant
 * `blocks`: the same products and sums in the same order as sample's general loop, which goes through memory after
 * every tap. */
static inline __attribute__((always_inline)) void sample_blocks(const float *const *p, const float *w, int blocks,
                                                                v8f *acc) {
    for (int b = 0; b < blocks; ++b) {
        v8f value;
        memcpy(&value, p[0] + 8 * b, sizeof value);
        acc[b] = w[0] * value;
    }
    for (int t = 1; t < 4; ++t) {
        if (!p[t]) continue;
        const float wt = w[t];
        for (int b = 0; b < blocks; ++b) {
            v8f value;
            memcpy(&value, p[t] + 8 * b, sizeof value);
            acc[b] += wt * value;
        }
    }
}

static inline __attribute__((always_inline)) void sample_into(const float *const *p, const float *w, int blocks,
                                                              float *dst) {
    v8f acc[4];
    sample_blocks(p, w, blocks, acc);
    for (int b = 0; b < blocks; ++b) memcpy(dst + 8 * b, &acc[b], sizeof acc[b]);
}

static inline __attribute__((always_inline)) void sample(const float *const *p, const float *w, int c, float *dst) {
    switch (c) {  /* the shipped stages' channels, each unrolled with its own constant */
        case 8: sample_into(p, w, 1, dst); return;
        case 16: sample_into(p, w, 2, dst); return;
        case 32: sample_into(p, w, 4, dst); return;
        default: break;
    }
    for (int k = 0; k < c; ++k) dst[k] = w[0] * p[0][k];
    for (int t = 1; t < 4; ++t) {
        if (!p[t]) continue;
        const float *src = p[t];
        const float wt = w[t];
        for (int k = 0; k < c; ++k) dst[k] += wt * src[k];
    }
}

/* The variance of one voxel over `blocks` blocks of 8 channels, the sums in registers (the same operations in the
 * same order as the general loop in variance_planes) into out (C). */
static inline __attribute__((always_inline)) void variance_voxel(const CostJob *job, const TapRow *rows, int x,
                                                                 const float *ref, int blocks, float *out) {
    v8f sum[4], sq[4];
    for (int b = 0; b < blocks; ++b) {
        memcpy(&sum[b], ref + 8 * b, sizeof sum[b]);
        sq[b] = sum[b] * sum[b];
    }
    float n = 1.f;
    for (int i = 0; i < job->n_src; ++i) {
        const float *p[4];
        float w[4];
        if (!row_tap(job, i, &rows[i], x, p, w)) continue;
        v8f acc[4];
        sample_blocks(p, w, blocks, acc);
        for (int b = 0; b < blocks; ++b) {
            sum[b] += acc[b];
            sq[b] += acc[b] * acc[b];
        }
        n += 1.f;
    }
    const v8f zero = {0.f};
    for (int b = 0; b < blocks; ++b) {
        const v8f mean = sum[b] / n;
        const v8f var = sq[b] / n - mean * mean;
        const v8f kept = (v8f)((v8i)var & (var > zero));  /* var > 0 ? var : 0 */
        memcpy(out + 8 * b, &kept, sizeof kept);
    }
}

/* Returns 0 on success, -1 when a buffer cannot be allocated. */
WIDE_VECTORS static int variance_planes(const CostJob *job) {
    const int H = job->H, W = job->W, C = job->C;
    float sum[MAX_CHANNELS], sq[MAX_CHANNELS], feat[MAX_CHANNELS];
    TapRow rows[MAX_SOURCES] = {{0}};
    const int vector_channels = C == 8 || C == 16 || C == 32;  /* the shipped stages' channels */
    void *tap_storage = vector_channels ? tap_rows_alloc(rows, job->n_src, W) : NULL;
    if (vector_channels && !tap_storage) return -1;
    for (int d = job->d0; d < job->d1; ++d) {
        for (int y = 0; y < H; ++y) {
            if (vector_channels)
                for (int i = 0; i < job->n_src; ++i)
                    row_taps(job, i, y, job->planes + (size_t)d * H * W + (size_t)y * W, &rows[i]);
            for (int x = 0; x < W; ++x) {
                const size_t pixel = (size_t)y * W + x;
                const float depth = job->planes[(size_t)d * H * W + pixel];
                const float *ref = job->ref + pixel * C;
                if (vector_channels) {  /* each channel count with its constant */
                    if (C == 8) variance_voxel(job, rows, x, ref, 1, sum);
                    else if (C == 16) variance_voxel(job, rows, x, ref, 2, sum);
                    else variance_voxel(job, rows, x, ref, 4, sum);
                    store(job, ((size_t)d * H * W + pixel) * C, sum, C);
                    continue;
                }
                for (int k = 0; k < C; ++k) { sum[k] = ref[k]; sq[k] = ref[k] * ref[k]; }
                float n = 1.f;
                for (int i = 0; i < job->n_src; ++i) {
                    const float *p[4];
                    float w[4];
                    if (!taps(job, i, (float)x, (float)(y + job->row0), depth, p, w)) continue;
                    sample(p, w, C, feat);
                    for (int k = 0; k < C; ++k) { sum[k] += feat[k]; sq[k] += feat[k] * feat[k]; }
                    n += 1.f;
                }
                for (int k = 0; k < C; ++k) {
                    const float mean = sum[k] / n;
                    const float var = sq[k] / n - mean * mean;
                    sum[k] = var > 0.f ? var : 0.f;
                }
                store(job, ((size_t)d * H * W + pixel) * C, sum, C);
            }
        }
    }
    free(tap_storage);
    return 0;
}

typedef struct {
    const float *project;    /* (K, C): the 1x1x1 conv's weight as the conv holds it */
    const float *project_b;  /* (K,) */
    const float *conv_w;     /* (K, 3, 3) */
    float conv_b;
    int K;
    int normalization;       /* NORM_VIEWS, NORM_WEIGHTS or NORM_WEIGHTS_FLOOR */
} WeightNet;

enum { NORM_VIEWS = 0, NORM_WEIGHTS = 1, NORM_WEIGHTS_FLOOR = 2 };
#define MIN_WEIGHT_SUM 1e-6f  /* cost_volume.py's _MIN_WEIGHT_SUM */

/* 1 / the divisor of a voxel's weighted sum: n valid sources whose weights sum to wsum (see the file header). */
static inline __attribute__((always_inline)) float inverse_divisor(int normalization, float n, float wsum) {
    if (normalization == NORM_VIEWS) return 1.f / (n > 1.f ? n : 1.f);
    float divisor = wsum;
    if (normalization == NORM_WEIGHTS_FLOOR && 0.5f * n > divisor) divisor = 0.5f * n;
    return 1.f / (divisor > MIN_WEIGHT_SUM ? divisor : MIN_WEIGHT_SUM);
}

/* The four lane sums of dot[0..3] in lanes 0..3 (and again in 4..7): pairs of lanes, then pairs of pairs, then the
 * two halves. */
static inline __attribute__((always_inline)) void sum4(const v8f *dot, v8f *out) {
    const v8i even = {0, 8, 2, 10, 4, 12, 6, 14}, odd = {1, 9, 3, 11, 5, 13, 7, 15};
    const v8i low = {0, 1, 8, 9, 4, 5, 12, 13}, high = {2, 3, 10, 11, 6, 7, 14, 15};
    const v8i halves = {4, 5, 6, 7, 0, 1, 2, 3};
    const v8f a = SHUFFLE2(dot[0], dot[1], even) + SHUFFLE2(dot[0], dot[1], odd);
    const v8f b = SHUFFLE2(dot[2], dot[3], even) + SHUFFLE2(dot[2], dot[3], odd);
    const v8f c = SHUFFLE2(a, b, low) + SHUFFLE2(a, b, high);
    *out = c + SHUFFLE2(c, c, halves);  /* lanes k and k + 4: the sum of dot[k] */
}

/* relu(the four dot products + bias) into hid[k * stride], k < 4. */
static inline __attribute__((always_inline)) void store_hidden4(const v8f *dot, const WeightNet *net, float *hid,
                                                                size_t stride) {
    const v8f bias = {net->project_b[0], net->project_b[1], net->project_b[2], net->project_b[3],
                      net->project_b[0], net->project_b[1], net->project_b[2], net->project_b[3]};
    const v8f zero = {0.f};
    v8f hidden;
    sum4(dot, &hidden);
    hidden += bias;
    hidden = (v8f)((v8i)hidden & (hidden > zero));  /* ReLU: the lanes above 0 keep their bits */
    for (int k = 0; k < 4; ++k) hid[k * stride] = hidden[k];
}

/* The hidden layer of one valid voxel from its bilinear taps, for K = 4 and `blocks` blocks of 8 channels:
 * (V_i - V_0)^2 into sqd (C), relu(P (V_i - V_0)^2 + p) into hid[k * stride]. */
static inline __attribute__((always_inline)) void hidden_from_taps(const float *const *p, const float *w,
                                                                   const float *ref, const WeightNet *net,
                                                                   int blocks, float *sqd, float *hid,
                                                                   size_t stride) {
    v8f acc[4];
    sample_blocks(p, w, blocks, acc);
    v8f dot[4] = {{0.f}, {0.f}, {0.f}, {0.f}};
    for (int b = 0; b < blocks; ++b) {
        v8f r;
        memcpy(&r, ref + 8 * b, sizeof r);
        const v8f diff = acc[b] - r;
        const v8f sq = diff * diff;
        memcpy(sqd + 8 * b, &sq, sizeof sq);
        for (int k = 0; k < 4; ++k) {
            v8f row;
            memcpy(&row, net->project + (size_t)k * 8 * blocks + 8 * b, sizeof row);
            dot[k] += row * sq;
        }
    }
    store_hidden4(dot, net, hid, stride);
}

/* Pass 1 of source i on row y of plane depths `depths`: (V_i - V_0)^2 into sq_row (W, C), the masked hidden
 * layer into hid_row (K, W + 2: channel-major, one zero column each side, pixel x at column x + 1) and the validity
 * into valid_row (W). */
static inline __attribute__((always_inline)) void adaptive_row_pass1(const CostJob *job, const WeightNet *net, int i, int y, const float *depths,
                                      float *sq_row, float *hid_row, unsigned char *valid_row, TapRow *taps_row) {
    const int W = job->W, C = job->C, K = net->K;
    float feat[MAX_CHANNELS];
    row_taps(job, i, y, depths + (size_t)y * W, taps_row);
    for (int x = 0; x < W; ++x) {
        const size_t pixel = (size_t)y * W + x;
        const float *p[4];
        float w[4];
        const size_t stride = (size_t)W + 2;
        float *hid = hid_row + (size_t)x + 1;
        if (!row_tap(job, i, taps_row, x, p, w)) {
            valid_row[x] = 0;
            for (int k = 0; k < K; ++k) hid[k * stride] = 0.f;
            continue;
        }
        valid_row[x] = 1;
        const float *ref = job->ref + pixel * C;
        float *sqd = sq_row + (size_t)x * C;
        if (K == 4 && (C == 8 || C == 16 || C == 32)) {
            /* the shipped sizes: sample, difference, square and the four hidden dot products with the channels in
             * registers (the same operations in the same order as the general path below) */
            if (C == 8) hidden_from_taps(p, w, ref, net, 1, sqd, hid, stride);
            else if (C == 16) hidden_from_taps(p, w, ref, net, 2, sqd, hid, stride);
            else hidden_from_taps(p, w, ref, net, 4, sqd, hid, stride);
            continue;
        }
        /* any other size: scalar, the reference's order */
        sample(p, w, C, feat);
        for (int c = 0; c < C; ++c) { const float diff = feat[c] - ref[c]; sqd[c] = diff * diff; }
        float acc[MAX_HIDDEN];
        for (int k = 0; k < K; ++k) acc[k] = net->project_b[k];
        for (int c = 0; c < C; ++c) {
            const float value = sqd[c];
            for (int k = 0; k < K; ++k) acc[k] += net->project[(size_t)k * C + c] * value;
        }
        for (int k = 0; k < K; ++k) hid[k * stride] = acc[k] > 0.f ? acc[k] : 0.f;
    }
}

/* One row and one hidden channel of the 1x3x3 weight conv: logits[x] += k0 h[x] + k1 h[x + 1] + k2 h[x + 2] over a
 * padded hidden row h (W + 2), 8 pixels per vector op. */
static inline __attribute__((always_inline)) void conv_row(float *restrict logits, const float *restrict h,
                                                           const float *restrict kern, int W) {
    const float k0 = kern[0], k1 = kern[1], k2 = kern[2];
    int x = 0;
    /* 8 pixels per step in GCC/Clang vector types (unaligned loads and stores through memcpy): the auto-vectoriser
     * leaves this loop scalar once it is inlined into adaptive_planes */
    const v8f b0 = {k0, k0, k0, k0, k0, k0, k0, k0}, b1 = {k1, k1, k1, k1, k1, k1, k1, k1},
              b2 = {k2, k2, k2, k2, k2, k2, k2, k2};
    for (; x + 8 <= W; x += 8) {
        v8f acc, h0, h1, h2;
        memcpy(&acc, logits + x, sizeof acc);
        memcpy(&h0, h + x, sizeof h0);
        memcpy(&h1, h + x + 1, sizeof h1);
        memcpy(&h2, h + x + 2, sizeof h2);
        acc += b0 * h0 + b1 * h1 + b2 * h2;
        memcpy(logits + x, &acc, sizeof acc);
    }
    for (; x < W; ++x) logits[x] += k0 * h[x] + k1 * h[x + 1] + k2 * h[x + 2];
}

/* exp(x) of 8 lanes: Cephes' single-precision exp (range reduction by ln 2 in two parts, a degree-5 polynomial on
 * [-ln2/2, ln2/2], the power of two put into the exponent bits), within 1 ulp of expf on a dense sweep of
 * [-80, 80], with x clamped there so that the result is a normal float. The sigmoid below reads only
 * 1 / (1 + exp(x)), which the clamp moves by less than 2e-35. */
static inline __attribute__((always_inline)) v8f exp8(v8f x) {
    const v8f hi = {80.f, 80.f, 80.f, 80.f, 80.f, 80.f, 80.f, 80.f};
    x = select8(x < -hi, -hi, x);
    x = select8(x > hi, hi, x);
    const v8f magic = {12582912.f, 12582912.f, 12582912.f, 12582912.f, 12582912.f, 12582912.f, 12582912.f,
                       12582912.f};  /* 1.5 * 2^23: adding and subtracting it rounds to the nearest integer */
    const v8f n = (x * 1.44269504088896341f + magic) - magic;
    const v8f r = x - n * 0.693359375f + n * 2.12194440e-4f;
    v8f p = r * 1.9875691500e-4f + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * (r * r) + r + 1.0f;
    const v8i pow2 = (__builtin_convertvector(n, v8i) + 127) << 23;
    return p * (v8f)pow2;
}

/* weights[x] = 1 / (1 + exp(-logits[x])) for x < W, 8 lanes at a time; both buffers hold a multiple of 8 floats. */
static inline __attribute__((always_inline)) void sigmoid_row(float *restrict weights, const float *restrict logits,
                                                              int W) {
    const v8f one = {1.f, 1.f, 1.f, 1.f, 1.f, 1.f, 1.f, 1.f};
    for (int x = 0; x < W; x += 8) {
        v8f logit;
        memcpy(&logit, logits + x, sizeof logit);
        const v8f weight = one / (one + exp8(-logit));
        memcpy(weights + x, &weight, sizeof weight);
    }
}

/* The weighted sum of one row for 8 * blocks channels: total[x] = sum_i valid_i w_i (V_i - V_0)^2 over its divisor
 * (the file header), the sources summed in order per voxel with the sums in registers. */
static inline __attribute__((always_inline)) void weighted_row(const float *const *sq_rows,
                                                               const unsigned char *const *ok_rows,
                                                               const float *weights, size_t row8, int S, int W,
                                                               int blocks, int normalization, float *total) {
    for (int x = 0; x < W; ++x) {
        v8f acc[4] = {{0.f}, {0.f}, {0.f}, {0.f}};
        float n = 0.f, wsum = 0.f;
        for (int i = 0; i < S; ++i) {
            if (!ok_rows[i][x]) continue;
            const float weight = weights[(size_t)i * row8 + x];
            const float *sqd = sq_rows[i] + (size_t)x * 8 * blocks;
            for (int b = 0; b < blocks; ++b) {
                v8f value;
                memcpy(&value, sqd + 8 * b, sizeof value);
                acc[b] += weight * value;
            }
            n += 1.f;
            wsum += weight;
        }
        const float inv = inverse_divisor(normalization, n, wsum);
        for (int b = 0; b < blocks; ++b) {
            const v8f mean = acc[b] * inv;
            memcpy(total + (size_t)x * 8 * blocks + 8 * b, &mean, sizeof mean);
        }
    }
}

/* Returns 0 on success, -1 when a buffer cannot be allocated.
 *
 * Rows are streamed: for plane d and row y, each source's pass 1 has already produced rows y and y + 1 (3-row
 * rings per source), so pass 2 (the 1x3x3 weight conv, the sigmoid and the weighted sum) reads only rows in cache,
 * and the running sum over sources is one row. */
WIDE_VECTORS static int adaptive_planes(const CostJob *job, const WeightNet *net) {
    const int H = job->H, W = job->W, C = job->C, K = net->K, S = job->n_src;
    const size_t hw = (size_t)H * W;
    float *sq = malloc(sizeof(float) * (size_t)S * 3 * W * C);    /* rings of (V_i - V_0)^2 rows */
    const size_t hid_stride = (size_t)W + 2;  /* padded hidden rows, see adaptive_row_pass1 */
    float *hidden = calloc((size_t)S * 3 * K * hid_stride, sizeof(float));  /* pad columns stay 0 */
    const size_t row8 = ((size_t)W + 7) / 8 * 8;  /* sigmoid_row works in whole vectors; the pad stays 0 */
    float *logits = calloc((1 + (size_t)S) * row8, sizeof(float));  /* a row of logits, then each source's weights */
    unsigned char *valid = malloc((size_t)S * 3 * W);
    float *total = malloc(sizeof(float) * (size_t)W * C);
    TapRow taps_row = {0};
    void *tap_storage = tap_rows_alloc(&taps_row, 1, W);
    if (!sq || !hidden || !logits || !valid || !total || !tap_storage) {
        free(sq); free(hidden); free(logits); free(valid); free(total); free(tap_storage);
        return -1;
    }
#define SQ(i, r) (sq + (((size_t)(i) * 3 + (size_t)((r) % 3)) * W) * C)
#define HID(i, r) (hidden + ((size_t)(i) * 3 + (size_t)((r) % 3)) * K * hid_stride)
#define VALID(i, r) (valid + ((size_t)(i) * 3 + (size_t)((r) % 3)) * W)
    for (int d = job->d0; d < job->d1; ++d) {
        const float *depths = job->planes + (size_t)d * hw;
        for (int i = 0; i < S; ++i) adaptive_row_pass1(job, net, i, 0, depths, SQ(i, 0), HID(i, 0), VALID(i, 0), &taps_row);
        for (int y = 0; y < H; ++y) {
            if (y + 1 < H)
                for (int i = 0; i < S; ++i)
                    adaptive_row_pass1(job, net, i, y + 1, depths, SQ(i, y + 1), HID(i, y + 1), VALID(i, y + 1),
                                       &taps_row);
            const float *sq_rows[MAX_SOURCES];
            const unsigned char *ok_rows[MAX_SOURCES];
            float *weights = logits + row8;  /* (S, row8) */
            for (int i = 0; i < S; ++i) {
                sq_rows[i] = SQ(i, y);
                ok_rows[i] = VALID(i, y);
                const float *rows[3] = {y > 0 ? HID(i, y - 1) : NULL, HID(i, y), y + 1 < H ? HID(i, y + 1) : NULL};
                /* the 1x3x3 weight conv for the whole row: x innermost, no branches (padded rows) */
                for (int x = 0; x < W; ++x) logits[x] = net->conv_b;
                for (int dy = 0; dy < 3; ++dy) {
                    if (!rows[dy]) continue;
                    for (int k = 0; k < K; ++k)
                        conv_row(logits, rows[dy] + (size_t)k * hid_stride, net->conv_w + 9 * k + 3 * dy, W);
                }
                sigmoid_row(weights + (size_t)i * row8, logits, W);
            }
            const int norm = net->normalization;
            if (C == 8) weighted_row(sq_rows, ok_rows, weights, row8, S, W, 1, norm, total);
            else if (C == 16) weighted_row(sq_rows, ok_rows, weights, row8, S, W, 2, norm, total);
            else if (C == 32) weighted_row(sq_rows, ok_rows, weights, row8, S, W, 4, norm, total);
            else
                for (int x = 0; x < W; ++x) {
                    float *acc = total + (size_t)x * C;
                    float n = 0.f, wsum = 0.f;
                    for (int c = 0; c < C; ++c) acc[c] = 0.f;
                    for (int i = 0; i < S; ++i) {
                        if (!ok_rows[i][x]) continue;
                        const float weight = weights[(size_t)i * row8 + x];
                        const float *sqd = sq_rows[i] + (size_t)x * C;
                        for (int c = 0; c < C; ++c) acc[c] += weight * sqd[c];
                        n += 1.f;
                        wsum += weight;
                    }
                    const float inv = inverse_divisor(norm, n, wsum);
                    for (int c = 0; c < C; ++c) acc[c] *= inv;
                }
            store(job, ((size_t)d * hw + (size_t)y * W) * C, total, W * C);
        }
    }
#undef SQ
#undef HID
#undef VALID
    free(sq); free(hidden); free(logits); free(valid); free(total); free(tap_storage);
    return 0;
}

static void *address(PyObject *value) {
    return PyLong_AsVoidPtr(value);
}

/* Parses the arguments shared by both kernels:
 * (ref, sources, geometry, planes, out, out_bf16, H, W, C, Hs, Ws, D, d0, d1, eps, tol, row0), addresses as ints. */
static int parse_job(PyObject *args, CostJob *job, Py_ssize_t first_extra, PyObject **extra) {
    PyObject *ref, *sources, *geometry, *planes, *out;
    PyObject *head = PyTuple_GetSlice(args, 0, first_extra);
    if (!head) return -1;
    int ok = PyArg_ParseTuple(head, "OOOOOiiiiiiiiiffi", &ref, &sources, &geometry, &planes, &out, &job->out_bf16,
                              &job->H, &job->W, &job->C, &job->Hs, &job->Ws, &job->D, &job->d0, &job->d1,
                              &job->eps, &job->tol, &job->row0);
    Py_DECREF(head);
    if (!ok) return -1;
    if (!PyTuple_Check(sources)) { PyErr_SetString(PyExc_TypeError, "sources must be a tuple of addresses"); return -1; }
    job->n_src = (int)PyTuple_GET_SIZE(sources);
    if (job->n_src < 1 || job->n_src > MAX_SOURCES) { PyErr_SetString(PyExc_ValueError, "1..64 source views"); return -1; }
    if (job->C < 1 || job->C > MAX_CHANNELS) { PyErr_SetString(PyExc_ValueError, "1..256 channels"); return -1; }
    if (job->d0 < 0 || job->d1 > job->D || job->d0 > job->d1) { PyErr_SetString(PyExc_ValueError, "bad plane range"); return -1; }
    job->ref = address(ref);
    job->geometry = address(geometry);
    job->planes = address(planes);
    job->out = address(out);
    for (int i = 0; i < job->n_src; ++i) job->src[i] = address(PyTuple_GET_ITEM(sources, i));
    for (Py_ssize_t k = first_extra; extra && k < PyTuple_GET_SIZE(args); ++k) extra[k - first_extra] = PyTuple_GET_ITEM(args, k);
    return PyErr_Occurred() ? -1 : 0;
}

static PyObject *variance(PyObject *self, PyObject *args) {
    (void)self;
    CostJob job;
    if (PyTuple_GET_SIZE(args) != 17) { PyErr_SetString(PyExc_TypeError, "variance takes 17 arguments"); return NULL; }
    if (parse_job(args, &job, 17, NULL) < 0) return NULL;
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = variance_planes(&job);
    Py_END_ALLOW_THREADS
    if (status < 0) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* adaptive(<17 job arguments>, project (K, C), project_b, conv_w, conv_b, K, normalization) */
static PyObject *adaptive(PyObject *self, PyObject *args) {
    (void)self;
    CostJob job;
    WeightNet net;
    PyObject *extra[6];
    if (PyTuple_GET_SIZE(args) != 23) { PyErr_SetString(PyExc_TypeError, "adaptive takes 23 arguments"); return NULL; }
    if (parse_job(args, &job, 17, extra) < 0) return NULL;
    net.project = address(extra[0]);
    net.project_b = address(extra[1]);
    net.conv_w = address(extra[2]);
    net.conv_b = (float)PyFloat_AsDouble(extra[3]);
    net.K = (int)PyLong_AsLong(extra[4]);
    net.normalization = (int)PyLong_AsLong(extra[5]);
    if (PyErr_Occurred()) return NULL;
    if (net.normalization < NORM_VIEWS || net.normalization > NORM_WEIGHTS_FLOOR) {
        PyErr_SetString(PyExc_ValueError, "normalization is 0 (views), 1 (weights) or 2 (weights_floor)");
        return NULL;
    }
    if (net.K < 1 || net.K > MAX_HIDDEN) { PyErr_SetString(PyExc_ValueError, "1..16 hidden channels"); return NULL; }
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = adaptive_planes(&job, &net);
    Py_END_ALLOW_THREADS
    if (status < 0) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"variance", variance, METH_VARARGS, "Variance cost of planes [d0, d1) of one batch item (see the file header)."},
    {"adaptive", adaptive, METH_VARARGS, "Adaptive cost (eq. 3 or a weighted mean) of planes [d0, d1) of one batch item."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fused_cost", "Fused CPU cost-volume kernels.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__fused_cost(void) { return PyModule_Create(&module); }
