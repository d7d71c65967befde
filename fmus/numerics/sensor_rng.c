/* sensor_rng.c -- counter-based SplitMix64 + Box-Muller; see sensor_rng.h. */
#include "sensor_rng.h"

#include <math.h>

#define FLX_SPLITMIX_GAMMA 0x9E3779B97F4A7C15ULL

static uint64_t splitmix64_mix(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

uint64_t flx_sensor_rng_key(int32_t seed) {
    /* Two mixing rounds so that neighbouring seeds give unrelated keys. */
    uint64_t s = (uint64_t)(uint32_t)seed;
    return splitmix64_mix(splitmix64_mix(s + 0x5DEECE66DULL) + FLX_SPLITMIX_GAMMA);
}

uint64_t flx_sensor_rng_u64(uint64_t key, uint64_t n) {
    return splitmix64_mix(key + (n + 1u) * FLX_SPLITMIX_GAMMA);
}

double flx_sensor_rng_uniform(uint64_t key, uint64_t n) {
    /* top 53 bits -> (0, 1): (k + 0.5) / 2^53, never 0 nor 1 */
    uint64_t k = flx_sensor_rng_u64(key, n) >> 11;
    return ((double)k + 0.5) * (1.0 / 9007199254740992.0);
}

double flx_sensor_rng_normal(uint64_t key, uint64_t k) {
    const double two_pi = 6.283185307179586476925286766559;
    double u1 = flx_sensor_rng_uniform(key, 2u * k);
    double u2 = flx_sensor_rng_uniform(key, 2u * k + 1u);
    return sqrt(-2.0 * log(u1)) * cos(two_pi * u2);
}
