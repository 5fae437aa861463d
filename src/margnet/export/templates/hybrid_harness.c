/* test harness: runs margnet_hybrid_step over arrays (not part of the exported estimator) */
#include "margnet_hybrid.h"

size_t margnet_hybrid_h_state_bytes(void);
long margnet_hybrid_h_run(long n, const float *gyr, const float *acc, const float *mag, const float *baro, float *out,
                          float *a0, int32_t *flags);

size_t margnet_hybrid_h_state_bytes(void)
{
    return margnet_hybrid_state_bytes();
}

long margnet_hybrid_h_run(long n, const float *gyr, const float *acc, const float *mag, const float *baro, float *out,
                          float *a0, int32_t *flags)
{
    margnet_hybrid_state s;
    long m = 0;
    margnet_hybrid_init(&s);
    for (long i = 0; i < n; ++i) {
        int f = margnet_hybrid_step(&s, gyr + 3 * i, acc + 3 * i, mag + 3 * i, baro[i], out + 3 * m);
        flags[i] = f;
        if (f & MARGNET_HYBRID_NEW) {
            for (int k = 0; k < 3; ++k) {
                a0[3 * m + k] = s.a0[k];
            }
            ++m;
        }
    }
    return m;
}
