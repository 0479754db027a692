/* What the native model kernels (_fused_cost.c, _head_conv.c) share: 8-float vector types and their shuffles, and
 * function multi-versioning. */
#ifndef RAMVSNET_VECTORS_H
#define RAMVSNET_VECTORS_H

/* On x86-64 the hot loops are compiled for AVX-512, AVX2 and baseline SSE2 and picked at load time, so one build
 * runs everywhere and uses the wide vectors where they exist. */
#if defined(RAMVSNET_TARGET_CLONES) && defined(__GNUC__) && !defined(__clang__)
#define WIDE_VECTORS __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define WIDE_VECTORS
#endif

/* 8 floats, for loops the auto-vectoriser leaves scalar; GCC and Clang lower it to the target's vector width */
typedef float v8f __attribute__((vector_size(32)));
typedef int v8i __attribute__((vector_size(32)));
#if defined(__clang__)
#define SHUFFLE2(a, b, mask) __builtin_shufflevector((a), (b), (mask)[0], (mask)[1], (mask)[2], (mask)[3], \
                                                     (mask)[4], (mask)[5], (mask)[6], (mask)[7])
#else
#define SHUFFLE2(a, b, mask) __builtin_shuffle((a), (b), (mask))
#endif

/* Helpers that take or return these vectors are always inlined, so no vector crosses a call and GCC's note that
 * the ABI of such calls differs between SSE2 and AVX does not apply. */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi"
#endif

#endif
