/* margnet_selftest.c: checks margnet_forward against ${n_vectors} vectors computed by margnet in Python
 * (float64). Prints 'max_rel_err E' (max |c - py| / max |py| over all vectors and outputs)
 * and exits with 1 when E > ${rtol}. Build: cc -std=c99 -O2 margnet_selftest.c margnet_model.c -lm */
#include <math.h>
#include <stdio.h>
#include "margnet_model.h"

${test_in}
${test_out}

int main(void)
{
    float out[MARGNET_N_OUT];
    double err = 0.0, scale = 0.0;
    for (int k = 0; k < ${n_vectors}; ++k) {
        margnet_forward(test_in[k], out);
        for (int i = 0; i < MARGNET_N_OUT; ++i) {
            double d = fabs((double)out[i] - test_out[k][i]);
            double r = fabs(test_out[k][i]);
            if (!(d <= err)) err = d;  /* also catches NaN */
            if (r > scale) scale = r;
        }
    }
    err = err / scale;
    printf("max_rel_err %.3e\n", err);
    return err <= ${rtol_literal} ? 0 : 1;
}
