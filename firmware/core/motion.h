/* The two wheels between the link endpoint and the step generators (portable).
 *
 * The link endpoint decides what the motors should do (enabled, two rates in milli-steps/s,
 * the session's acceleration limit); motion_set() takes that, and motion_plan(), called on
 * every main-loop pass, ramps each wheel towards its rate every STEP_PLAN_MS and gives the
 * step generators a new order when a rate changed.
 *
 * Stopping is never ramped: disabled (ENABLE clear, the watchdog, a refused command, a new
 * session) means no more pulses at once and the drivers off. Ramps apply to the rates of an
 * enabled robot, including a commanded rate of 0.
 */
#ifndef CP_MOTION_H
#define CP_MOTION_H

#include <stdint.h>

#include "stepper.h"

typedef struct {
    ramp_t ramp[2];             /* 0 right, 1 left */
    step_order_t order[2];      /* the generators' current orders */
    uint8_t enabled;            /* drivers on */
    uint32_t last_plan_ms;
} motion_t;

void motion_init(motion_t *m, uint32_t now_ms);

/* New targets from the link; accel_10 is the session's max_step_accel_10 [10 steps/s^2].
 * Returns a mask of the wheels whose order changed (bit 0 right, bit 1 left). */
uint8_t motion_set(motion_t *m, uint8_t enabled, int32_t rate_r_msps, int32_t rate_l_msps,
                   uint16_t accel_10);

/* Ramp step; returns the mask of wheels whose order changed. */
uint8_t motion_plan(motion_t *m, uint32_t now_ms);

#endif
