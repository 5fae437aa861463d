/* margnet_hybrid.h: the default estimator of margnet ${version} on board, raw MARG samples -> true acceleration.
 * ${label}
 * Model spec ${spec}; settings from ${source}.
 *
 * int margnet_hybrid_step(margnet_hybrid_state *s, const float gyr[3], const float acc[3], const float mag[3],
 *                         float baro_m, float acc_world_out[3]);
 *   call at the raw rate (${raw_rate} Hz): gyr rad/s, acc m/s^2 (specific force), mag uT, body FLU;
 *   baro_m barometric altitude, m, any offset (${baro_note}).
 *   Every MARGNET_HYBRID_DECIMATION-th call writes acc_world_out (m/s^2, world ENU) and returns
 *   MARGNET_HYBRID_NEW; otherwise 0. MARGNET_HYBRID_HELD is OR-ed in when a non-finite raw component was
 *   replaced by its last finite value (0 before the first one); MARGNET_HYBRID_CALIBRATED when the base
 *   filter's bias is known and subtracted from this output.
 * Decimation: ${method} over ${decimation} samples; NN rate ${nn_rate} Hz; filters: ${filters}.
 * Bias handler: ${bias_note}. Z: ${z_note}. Axes: ${axes_note}.
 * margnet_hybrid_init() once before the first step. No allocation, no globals; float32 throughout. */
#ifndef MARGNET_HYBRID_H
#define MARGNET_HYBRID_H

#include <stddef.h>
#include <stdint.h>
#include "margnet_filters.h"

#define MARGNET_HYBRID_RAW_RATE_HZ ${raw_rate_literal}
#define MARGNET_HYBRID_DECIMATION ${decimation}
#define MARGNET_HYBRID_NN_RATE_HZ ${nn_rate_literal}
#define MARGNET_HYBRID_N_RAW ${n_raw}        /* gyr, acc, mag (and the barometer) */
#define MARGNET_HYBRID_USES_BARO ${uses_baro}  /* 0: baro_m is ignored */
#define MARGNET_HYBRID_NEW 1         /* margnet_hybrid_step wrote a new acc_world_out */
#define MARGNET_HYBRID_HELD 2        /* a non-finite raw component was replaced by its last finite value */
#define MARGNET_HYBRID_CALIBRATED 4  /* the base filter's bias is known and subtracted */
${sizes}

#ifdef __cplusplus
extern "C" {
#endif

${bias_type}
typedef struct margnet_hybrid_state {
${fields}
} margnet_hybrid_state;

void margnet_hybrid_init(margnet_hybrid_state *s);
int margnet_hybrid_step(margnet_hybrid_state *s, const float gyr[3], const float acc[3], const float mag[3],
                        float baro_m, float acc_world_out[3]);
size_t margnet_hybrid_state_bytes(void);

#ifdef __cplusplus
}
#endif

#endif /* MARGNET_HYBRID_H */
