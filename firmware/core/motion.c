/* Wheels between the link endpoint and the step generators; see motion.h. */
#include "motion.h"

void motion_init(motion_t *m, uint32_t now_ms)
{
    uint8_t w;
    for (w = 0; w < 2; w++) {
        m->ramp[w].rate = 0;
        m->ramp[w].goal = 0;
        m->ramp[w].accel = 0;
        m->order[w].half = 0;
        m->order[w].frac = 0;
        m->order[w].dir = 1;
    }
    m->enabled = 0;
    m->last_plan_ms = now_ms;
}

uint8_t motion_set(motion_t *m, uint8_t enabled, int32_t rate_r_msps, int32_t rate_l_msps,
                   uint16_t accel_10)
{
    uint8_t changed = 0, w;
    uint32_t accel = (uint32_t)accel_10 * 10u;
    if (accel > STEP_ACCEL_HARD_MAX)
        accel = STEP_ACCEL_HARD_MAX;
    m->ramp[0].goal = rate_r_msps;
    m->ramp[1].goal = rate_l_msps;
    for (w = 0; w < 2; w++) {
        m->ramp[w].accel = accel;
        if (!enabled && (m->ramp[w].rate || m->order[w].half)) {
            ramp_stop(&m->ramp[w]);
            step_order(0, &m->order[w]);
            changed |= (uint8_t)(1u << w);
        }
    }
    m->enabled = enabled;
    return changed;
}

uint8_t motion_plan(motion_t *m, uint32_t now_ms)
{
    uint32_t dt = now_ms - m->last_plan_ms;
    uint8_t changed = 0, w;
    if (dt < STEP_PLAN_MS)
        return 0;
    m->last_plan_ms = now_ms;
    if (!m->enabled)
        return 0;
    for (w = 0; w < 2; w++) {
        if (ramp_advance(&m->ramp[w], (uint16_t)(dt > 0xFFFFu ? 0xFFFFu : dt))) {
            step_order(m->ramp[w].rate, &m->order[w]);
            changed |= (uint8_t)(1u << w);
        }
    }
    return changed;
}
