// Function multiversioning for the solvers' hot loops: a function marked
// DXCT_VECTOR_CLONES is compiled for AVX2 and for the baseline x86-64, and
// the loader picks the one the CPU runs (GCC/Clang target_clones, an ELF
// ifunc); the build stays portable. The loops it calls are forced inline
// (DXCT_FORCE_INLINE) so that they are compiled into each clone. Elsewhere
// both macros are plain functions. Only element-wise operations differ
// between the clones (no FMA contraction in ISO C++ mode, reductions keep
// their order), so both give the same bits.
#pragma once

#if defined(__x86_64__) && defined(__GNUC__) && defined(__ELF__)
#define DXCT_VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#define DXCT_FORCE_INLINE __attribute__((always_inline)) inline
#else
#define DXCT_VECTOR_CLONES
#define DXCT_FORCE_INLINE inline
#endif
