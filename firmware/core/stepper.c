/* Step planning (main loop side); see stepper.h. */
#include "stepper.h"

void stepgen_init(stepgen_t *g)
{
    g->next.half = 0;
    g->next.frac = 0;
    g->next.dir = 1;
    g->next_new = 0;
    g->cur = g->next;
    g->elapsed = 0;
    g->target = 0xFFFFFFFFUL;
    g->delta = STEP_CHUNK;
    g->edge = 0;
    g->level = 0;
    g->acc = 0;
    g->dir = 1;
    g->steps = 0;
}

uint16_t stepgen_start(stepgen_t *g)
{
    g->edge = 0;
    g->delta = STEP_CHUNK;
    return g->delta;
}

uint8_t ramp_advance(ramp_t *r, uint16_t dt_ms)
{
    if (dt_ms > STEP_PLAN_MAX_DT_MS)
        dt_ms = STEP_PLAN_MAX_DT_MS;
    int32_t step = (int32_t)(r->accel * dt_ms);      /* accel <= 20000: no overflow */
    int32_t diff = r->goal - r->rate;
    if (diff == 0)
        return 0;
    if (diff > step)
        diff = step;
    else if (diff < -step)
        diff = -step;
    r->rate += diff;
    return diff != 0;
}

void ramp_stop(ramp_t *r)
{
    r->rate = 0;
    r->goal = 0;
}

void step_order(int32_t rate_msps, step_order_t *o)
{
    /* half period = STEP_TICK_HZ / (2 rate) = 1e9 / rate_msps ticks at 2 MHz */
    uint32_t num = (uint32_t)(STEP_TICK_HZ / 2u * 1000u);
    uint32_t r = rate_msps < 0 ? (uint32_t)(-(rate_msps + 1)) + 1u : (uint32_t)rate_msps;
    if (r == 0) {               /* keep DIR where it is: no needless DIR edge at a stop */
        o->half = 0;
        o->frac = 0;
        return;
    }
    o->dir = rate_msps > 0;
    o->half = num / r;
    o->frac = (uint8_t)(((num % r) << 8) / r);   /* remainder < r <= 4e6: fits 32 bits */
}
