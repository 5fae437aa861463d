/* test harness: runs margnet_step over arrays (not part of the exported chain) */
#include "margnet_chain.h"

size_t margnet_h_state_bytes(void);
long margnet_h_run(long n, const float *gyr, const float *acc, const float *mag, float *out, float *inputs,
                   int32_t *flags);

size_t margnet_h_state_bytes(void)
{
    return margnet_state_bytes();
}

long margnet_h_run(long n, const float *gyr, const float *acc, const float *mag, float *out, float *inputs,
                   int32_t *flags)
{
    margnet_state s;
    long m = 0;
    margnet_init(&s);
    for (long i = 0; i < n; ++i) {
        int f = margnet_step(&s, gyr + 3 * i, acc + 3 * i, mag + 3 * i, out + 3 * m);
        flags[i] = f;
        if (f & MARGNET_NEW) {
            for (int k = 0; k < MARGNET_N_IN; ++k) {
                inputs[m * MARGNET_N_IN + k] = s.in[k];
            }
            ++m;
        }
    }
    return m;
}
