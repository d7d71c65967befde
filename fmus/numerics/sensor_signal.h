/*
 * sensor_signal.h -- small signal-chain blocks shared by the sensor/actuator FMUs
 * (MotorAmplifier, StrainGauge, Encoder): mid-tread quantisation with clipping and the
 * exact (zero-order-hold) discretisation of a first-order lag.
 */
#ifndef FLX_SENSOR_SIGNAL_H
#define FLX_SENSOR_SIGNAL_H

#include <stdint.h>

/* Mid-tread quantiser of a `bits`-bit two's-complement converter spanning [-range, range]:
 * LSB = 2 range / 2^bits, levels k LSB with k in [-2^(bits-1), 2^(bits-1) - 1]; rounds to
 * the nearest level (halves away from zero) and clips to the end levels, so the largest
 * positive output is range - LSB. bits == 0: ideal converter, returns x unchanged.
 * Requires range > 0, 0 <= bits <= 32 and finite x. */
double flx_sensor_quantize_midtread(double x, double range, int32_t bits);

/* LSB of that converter (0 for bits == 0). */
double flx_sensor_lsb(double range, int32_t bits);

/* One step of the first-order lag  T dx/dt = u - x  over a step h with u held constant,
 * integrated exactly: x(h) = u + (x0 - u) exp(-h / T). T <= 0 returns u (no lag). */
double flx_sensor_first_order_step(double x0, double u, double T, double h);

/* Time constant of a first-order low-pass with -3 dB cut-off `cutoff_hz`: 1 / (2 pi f_c). */
double flx_sensor_time_constant(double cutoff_hz);

#endif /* FLX_SENSOR_SIGNAL_H */
