/* What a firmware does at boot with the exported library: the self-test, then one step on a
 * finite and on a NaN input. Exit 0 only when all three behave. */
#include <math.h>
#include <stdio.h>

#include "policy.h"

int main(void)
{
    float in[POLICY_IN_DIM] = {0.0f};
    float out[POLICY_OUT_DIM];
    const float worst = policy_self_test();
    const int rc_ok = policy_infer(in, out);
    int rc_nan;

    in[0] = NAN;
    rc_nan = policy_infer(in, out);
    printf("self-test %g rc %d nan-rc %d out0 %g\n", (double)worst, rc_ok, rc_nan, (double)out[0]);
#ifdef POLICY_STATE_DIM
    {
        policy_ctx_t ctx;
        float state[POLICY_STATE_DIM] = {0.0f};
        float command[POLICY_OUT_DIM];
        policy_init(&ctx);
        if (policy_step(&ctx, state, command) != POLICY_OK) {
            return 1;
        }
        printf("step command0 %g\n", (double)command[0]);
    }
#endif
    return (worst < POLICY_SELF_TEST_TOL && rc_ok == POLICY_OK && rc_nan == POLICY_ERR_INPUT_NONFINITE
            && out[0] == 0.0f) ? 0 : 1;
}
