/*
 * policy.h - a stand-in for the exported policy (build/export/<name>/policy.h), with the same
 * API, so that the firmware core can be tested and fuzzed without a trained run.
 * command = clip(gain * (x + 2 theta + 0.1 x_dot + 0.2 theta_dot) + 2 prev_action, +-4 N);
 * the knobs below let a test make it misbehave.
 */
#ifndef POLICY_H
#define POLICY_H

#ifdef __cplusplus
extern "C" {
#endif

#define POLICY_STATE_DIM 4u
#define POLICY_IN_DIM 5u
#define POLICY_OUT_DIM 1u
#define POLICY_OK 0
#define POLICY_ERR_INPUT_NONFINITE (-1)
#define POLICY_SELF_TEST_TOL 0x1.4f8b58p-17f /* 1e-5, as common/targets.py SELF_TEST_TOL */

typedef struct {
    float prev_action[POLICY_OUT_DIM];
} policy_ctx_t;

extern float stub_policy_gain;            /* default 1 */
extern int stub_policy_clip;              /* 0: return unclipped (a misbehaving policy) */
extern float stub_policy_self_test_error; /* what policy_self_test() reports, default 0 */

void policy_init(policy_ctx_t *ctx);
int policy_step(policy_ctx_t *ctx, const float state[POLICY_STATE_DIM],
                float command[POLICY_OUT_DIM]);
float policy_self_test(void);

#ifdef __cplusplus
}
#endif

#endif /* POLICY_H */
