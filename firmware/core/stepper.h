/* Step pulse planning and generation for two stepper drivers (STEP/DIR/EN).
 *
 * Split the grbl way: the main loop does the maths, the timer interrupt only schedules
 * compares.
 *
 *   main loop, every STEP_PLAN_MS:   ramp_advance() moves each wheel's rate towards its goal
 *                                    by at most accel * dt; step_order() turns the rate into
 *                                    a half period in timer ticks (two 32-bit divisions) and
 *                                    the board layer hands it to the ISR in a critical section.
 *   timer ISR, at each compare match: stepgen_match() picks up a new order, decides whether
 *                                    the next match is an edge or only a wait, and returns the
 *                                    delta to add to the compare register and the level the
 *                                    output-compare unit drives at that match.
 *
 * The STEP pins are output-compare pins toggled by the timer hardware, so an edge happens
 * exactly at its compare value, whatever the interrupt latency: the ISR only has to finish
 * before the next compare value, at least STEP_MIN_DELTA ticks later. A half period longer
 * than STEP_CHUNK (rates below 250 steps/s, and so everything beyond the 16-bit compare
 * range) is split into waits of at most STEP_CHUNK ticks during which the board disconnects
 * the compare unit and holds the pin at its level. The same waits let the ISR pick up a new
 * order within STEP_CHUNK ticks (2 ms) at any rate, including standstill.
 *
 * The duty cycle is 50 %; a step is a rising edge. DIR changes only while STEP is low, at
 * least STEP_MIN_DELTA ticks (100 us) before the next rising edge (drivers need < 1 us).
 * The step counter counts rising edges, + while DIR is forward.
 *
 * Portable C99, no AVR headers: the host tests run exactly this code.
 */
#ifndef CP_STEPPER_H
#define CP_STEPPER_H

#include <stdint.h>

#define STEP_TICK_HZ 2000000UL      /* timer ticks per second: 16 MHz / prescaler 8 */
#define STEP_MIN_DELTA 200u         /* ticks (100 us): closest compare after the previous one:
                                     * > every handler once (bench_firmware.py: 1123 cycles) */
#define STEP_CHUNK 4000u            /* ticks (2 ms): longest wait between two interrupts */
#define STEP_PLAN_MS 2u             /* main-loop ramp period [ms] */
#define STEP_PLAN_MAX_DT_MS 4u      /* a late main loop ramps less, never faster */

/* Hard limits of this firmware; a session asks for limits at or below them. */
#define STEP_RATE_HARD_MAX 4000u    /* [steps/s]: half period 250 ticks > STEP_MIN_DELTA */
#define STEP_ACCEL_HARD_MAX 20000u  /* [steps/s^2] */

/* One wheel's order to the ISR: the half period of the step signal and the direction. */
typedef struct {
    uint32_t half;      /* half period, integer part [ticks]; 0 = no pulses */
    uint8_t frac;       /* half period, fractional part [1/256 tick] */
    uint8_t dir;        /* 1 = forward (DIR pin high) */
} step_order_t;

/* State of one step generator. `next` and `next_new` are written by the main loop inside a
 * critical section (board_step_order()); everything else belongs to the ISR, except `steps`,
 * which the main loop reads inside a critical section. */
typedef struct {
    step_order_t next;
    volatile uint8_t next_new;
    step_order_t cur;
    uint32_t elapsed;       /* ticks from the last edge to the last match */
    uint32_t target;        /* length of the half period in progress [ticks] */
    uint16_t delta;         /* ticks from the last match to the scheduled one */
    uint8_t edge;           /* 1 if the scheduled match is an edge */
    uint8_t level;          /* STEP level now */
    uint8_t acc;            /* fractional tick accumulator */
    uint8_t dir;            /* DIR level now (the board writes it to the pin) */
    volatile int32_t steps; /* rising edges, + forward */
} stepgen_t;

/* Rate ramp of one wheel, main loop only. Rates in milli-steps/s (microsteps included). */
typedef struct {
    int32_t rate;           /* rate now */
    int32_t goal;           /* commanded rate */
    uint32_t accel;         /* limit [steps/s^2] = [milli-steps/s per ms] */
} ramp_t;

void stepgen_init(stepgen_t *g);

/* Start the ISR cycle: the first match is `delta` ticks after the compare value the board
 * starts from, and it is a wait. */
uint16_t stepgen_start(stepgen_t *g);

/* Move the rate towards the goal by at most accel * min(dt_ms, STEP_PLAN_MAX_DT_MS).
 * Returns 1 if the rate changed. */
uint8_t ramp_advance(ramp_t *r, uint16_t dt_ms);

/* Stop at once (watchdog, fault, disable): rate and goal 0. */
void ramp_stop(ramp_t *r);

/* The ISR order for a rate [milli-steps/s]; |rate| is taken as is (callers bound it). */
void step_order(int32_t rate_msps, step_order_t *o);

/* Called by the timer ISR at each compare match of this generator's channel. Afterwards
 * g->delta is what to add to the compare register, g->edge says whether the next match is an
 * edge (the unit toggles the pin) or a wait (the pin holds g->level), g->dir is the DIR level
 * to write; the return value is the STEP level after the next match. The worst case of the
 * whole ISR is printed by benchmarks/bench_firmware.py. */
#if defined(__GNUC__)
#define STEP_ISR_INLINE static inline __attribute__((always_inline))
#else
#define STEP_ISR_INLINE static inline
#endif
STEP_ISR_INLINE uint8_t stepgen_match(stepgen_t *g)
{
    uint8_t fresh = 0;
    if (g->edge) {
        g->level ^= 1u;
        g->elapsed = 0;
        fresh = 1;
        if (g->level)
            g->steps += g->dir ? 1 : -1;
    } else if (g->elapsed < 0x80000000UL) {
        g->elapsed += g->delta;
    }
    if (g->next_new) {
        g->cur.half = g->next.half;     /* field by field: a struct copy is a loop on AVR */
        g->cur.frac = g->next.frac;
        g->cur.dir = g->next.dir;
        g->next_new = 0;
        fresh = 1;
    }
    if (!g->level)
        g->dir = g->cur.dir;
    if (fresh) {
        if (g->cur.half) {
            uint8_t acc = (uint8_t)(g->acc + g->cur.frac);
            g->target = g->cur.half + (acc < g->acc ? 1u : 0u);
            g->acc = acc;
        } else {
            g->target = g->level ? g->elapsed : 0xFFFFFFFFUL;   /* end the pulse, then idle */
        }
    }
    uint32_t remaining = g->target > g->elapsed + STEP_MIN_DELTA
                         ? g->target - g->elapsed : STEP_MIN_DELTA;
    if (g->target == 0xFFFFFFFFUL) {
        g->edge = 0;
        g->delta = STEP_CHUNK;
    } else if (remaining > STEP_CHUNK) {
        g->edge = 0;
        g->delta = remaining > 2u * STEP_CHUNK ? STEP_CHUNK : (uint16_t)(remaining / 2u);
    } else {
        g->edge = 1;
        g->delta = (uint16_t)remaining;
    }
    return g->edge ? (uint8_t)!g->level : g->level;
}

#endif
