/* sensor_signal.c -- quantisation and first-order lag; see sensor_signal.h. */
#include "sensor_signal.h"

#include <math.h>

double flx_sensor_lsb(double range, int32_t bits) {
    if (bits <= 0) return 0.0;
    return 2.0 * range / ldexp(1.0, bits);
}

double flx_sensor_quantize_midtread(double x, double range, int32_t bits) {
    if (bits <= 0) return x;
    double lsb = flx_sensor_lsb(range, bits);
    double kmax = ldexp(1.0, bits - 1) - 1.0;
    double kmin = -ldexp(1.0, bits - 1);
    double k = round(x / lsb);
    if (k != k) k = 0.0; /* 0/0 when the LSB underflows to zero (denormal range): read zero */
    if (k > kmax) k = kmax;
    if (k < kmin) k = kmin;
    return k * lsb;
}

double flx_sensor_first_order_step(double x0, double u, double T, double h) {
    if (!(T > 0.0)) return u;
    return u + (x0 - u) * exp(-h / T);
}

double flx_sensor_time_constant(double cutoff_hz) {
    const double two_pi = 6.283185307179586476925286766559;
    return 1.0 / (two_pi * cutoff_hz);
}
