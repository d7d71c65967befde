/*
 * sensor_rng.h -- counter-based Gaussian random numbers for the sensor FMUs.
 *
 * The n-th number of a stream is a pure function of (key, n): the generator state is a
 * 64-bit key derived from the user's seed and a 64-bit counter, both plain integers that
 * live in the model's ModelState, so FMU state get/set and reset reproduce a sequence
 * bit for bit (for the same seed and the same sequence of communication step sizes).
 *
 * Uniforms: the SplitMix64 output function (Steele, Lea, Flood 2014) applied to
 * key + (n + 1) * 0x9E3779B97F4A7C15, i.e. the n-th output of SplitMix64 seeded with key.
 * Gaussians: Box-Muller with two consecutive uniforms (2k, 2k+1) per normal number; the
 * sine partner is discarded so that sample k depends on the counter only. No libc rand().
 */
#ifndef FLX_SENSOR_RNG_H
#define FLX_SENSOR_RNG_H

#include <stdint.h>

/* Derive the stream key from a user seed (any int32 value, including 0 and negatives). */
uint64_t flx_sensor_rng_key(int32_t seed);

/* The n-th 64-bit output of the stream `key`. */
uint64_t flx_sensor_rng_u64(uint64_t key, uint64_t n);

/* The n-th uniform number of the stream in the open interval (0, 1), 53-bit resolution. */
double flx_sensor_rng_uniform(uint64_t key, uint64_t n);

/* The k-th standard normal number N(0, 1) of the stream (uses uniforms 2k and 2k+1). */
double flx_sensor_rng_normal(uint64_t key, uint64_t k);

#endif /* FLX_SENSOR_RNG_H */
