/* The stand-in controller's sizes (the quadruped's: 51 measured entries, 12 joint targets). */
#ifndef POLICY_CTL_H
#define POLICY_CTL_H
#define POLICY_CTL_STATE_DIM 51
#define POLICY_CTL_OUT_DIM 12
typedef struct {
    unsigned int steps;
} policy_ctl_ctx_t;
#endif
