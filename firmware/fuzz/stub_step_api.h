/*
 * stub_step_api.h - the step API's calls (contract C1) as both stand-in policies declare them:
 * their policy_step.h defines POLICY_STEP_STATE_DIM, POLICY_STEP_OUT_DIM and policy_step_ctx_t,
 * then includes this.
 */
#ifndef STUB_STEP_API_H
#define STUB_STEP_API_H

void policy_step_reset(policy_step_ctx_t *ctx, const float state[POLICY_STEP_STATE_DIM]);
int policy_step(policy_step_ctx_t *ctx, const float state[POLICY_STEP_STATE_DIM],
                float out[POLICY_STEP_OUT_DIM]);
float policy_step_self_test(void);

#endif /* STUB_STEP_API_H */
