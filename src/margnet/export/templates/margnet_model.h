/* margnet_model.h: ${label} network exported by margnet ${version}
 * from ${source} (spec ${spec}).
 *
 * void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT]);
 *   in  : raw channels (SI units, as the dataset stores them), delay-major:
 *         in[t * MARGNET_N_CH + c] = channel c of the sample t steps ago.
 *   out : true external acceleration [X, Y, Z], m/s^2, world ENU (gravity removed).
 * Pure function: no global state, no allocation; ${needs}.
 *
 * Channel order of in[]:
${channel_table}
 */
#ifndef MARGNET_MODEL_H
#define MARGNET_MODEL_H

#define MARGNET_N_CH ${n_ch}      /* raw channels per sample */
#define MARGNET_N_TAPS ${n_taps}    /* samples per input (delay line x(t), x(t-1), ...) */
#define MARGNET_N_IN ${n_in}      /* MARGNET_N_CH * MARGNET_N_TAPS */
#define MARGNET_N_OUT ${n_out}
#define MARGNET_N_PARAMS ${n_params}   /* weights + biases */

#ifdef __cplusplus
extern "C" {
#endif

void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT]);

#ifdef __cplusplus
}
#endif

#endif /* MARGNET_MODEL_H */
