/* output "effective" (features.bias.baro_fuse_z): a_z + LP(a_eff - a_z), a_eff = (v_z[k] - v_z[k-1]) * rate,
 * a_eff[0] = a_z[0]; the low-pass (lp_tau_s) started at that first, zero, correction */
static void hyb_baro_effective(margnet_hybrid_state *s, float az, float out[3])
{
    float eff = (s->kx[1] - s->kv_prev) * hyb_nn_rate;
    s->kc_lp += hyb_baro_lp_a * ((eff - az) - s->kc_lp);
    out[2] = az + s->kc_lp;
}

static void hyb_baro_stage(margnet_hybrid_state *s, float az, float z, float out[3])
{
    if (s->k == 0) {
        hyb_baro_start(s, z);
        hyb_baro_update(s, z);
        out[2] = az;
    } else {
        hyb_baro_predict(s);
        hyb_baro_update(s, z);
        hyb_baro_effective(s, az, out);
    }
    s->kv_prev = s->kx[1];
    s->ku_prev = az;
}

