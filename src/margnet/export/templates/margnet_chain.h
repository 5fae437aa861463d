/* margnet_chain.h: the onboard chain of margnet ${version}, raw MARG samples -> true acceleration.
 * Model spec ${spec}; settings from ${source}.
 *
 * int margnet_step(margnet_state *s, const float gyr[3], const float acc[3], const float mag[3],
 *                  float acc_world_out[3]);
 *   call at the raw rate (${raw_rate} Hz): gyr rad/s, acc m/s^2 (specific force), mag uT,
 *   body FLU. Every MARGNET_DECIMATION-th call writes acc_world_out (m/s^2, world ENU) and
 *   returns MARGNET_NEW; otherwise 0. MARGNET_HELD is OR-ed in when a non-finite raw component
 *   was replaced by its last finite value (0 before the first one).
 * Decimation: ${method} over ${decimation} samples; NN rate ${nn_rate} Hz; filters: ${filters}.${imuf_note}
 * margnet_init() once before the first step. No allocation, no globals. */
#ifndef MARGNET_CHAIN_H
#define MARGNET_CHAIN_H

#include <stddef.h>
#include <stdint.h>
#include "margnet_model.h"
#include "margnet_filters.h"

#define MARGNET_RAW_RATE_HZ ${raw_rate_literal}
#define MARGNET_DECIMATION ${decimation}
#define MARGNET_NN_RATE_HZ ${nn_rate_literal}
#define MARGNET_NEW 1   /* margnet_step wrote a new acc_world_out */
#define MARGNET_HELD 2  /* a non-finite raw component was replaced by its last finite value */

#ifdef __cplusplus
extern "C" {
#endif

typedef struct margnet_state {
${fields}
} margnet_state;

void margnet_init(margnet_state *s);
int margnet_step(margnet_state *s, const float gyr[3], const float acc[3], const float mag[3],
                 float acc_world_out[3]);
size_t margnet_state_bytes(void);

#ifdef __cplusplus
}
#endif

#endif /* MARGNET_CHAIN_H */
