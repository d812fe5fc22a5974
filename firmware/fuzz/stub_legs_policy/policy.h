/* A stand-in network for the legged firmware's fuzzer: the quadruped's sizes, no model. */
#ifndef POLICY_H
#define POLICY_H
#define POLICY_OK 0
#define POLICY_ERR_OUTPUT_NONFINITE (-2)
#define POLICY_SELF_TEST_TOL 1e-5f
float policy_self_test(void);
extern float stub_legs_gain; /* the fuzzer's knob: targets = gain * q */
#endif
