/* Host driver of the step planner and generators (core/stepper.c, core/motion.c), for
 * test/test_firmware_core.py. It plays Timer1 of the ATmega2560 exactly: two output-compare
 * channels on a 2 MHz counter, each match running stepgen_match() and driving its pin as the
 * board ISR does (set / clear on match), and the main loop calling motion_plan() every ms.
 *
 * stdin, one command per line, times in ms, increasing:
 *   <t> set <enabled> <rate_r_msps> <rate_l_msps> <accel_10>    motion_set() at t
 *   <t> stall <ms>            the main loop does not run for ms (a long crypto operation)
 *   <t> end
 * stdout: "R w tick dir" rising edges, "F w tick" falling edges, "D w tick dir" DIR pin
 * changes (at the ISR of that match), "C w steps" the step counters at the end.
 */
#include <inttypes.h>
#include <stdio.h>
#include <string.h>

#include "motion.h"
#include "stepper.h"

#define TICKS_PER_MS (STEP_TICK_HZ / 1000u)

static stepgen_t gen[2];
static uint64_t next_match[2];
static uint8_t pin[2], dir_pin[2], drive[2];   /* drive: level the next match gives */

static void match(uint8_t w)
{
    uint64_t t = next_match[w];
    if (drive[w] != pin[w]) {
        pin[w] = drive[w];
        if (pin[w])
            printf("R %u %" PRIu64 " %u\n", w, t, dir_pin[w]);
        else
            printf("F %u %" PRIu64 "\n", w, t);
    }
    drive[w] = stepgen_match(&gen[w]);
    next_match[w] = t + gen[w].delta;
    if (gen[w].dir != dir_pin[w]) {
        dir_pin[w] = gen[w].dir;
        printf("D %u %" PRIu64 " %u\n", w, t, dir_pin[w]);
    }
}

static void run_timer_until(uint64_t t)
{
    for (;;) {
        uint8_t w = next_match[0] <= next_match[1] ? 0 : 1;
        if (next_match[w] > t)
            return;
        match(w);
    }
}

static void give_orders(motion_t *m, uint8_t changed)
{
    for (uint8_t w = 0; w < 2; w++)
        if (changed & (1u << w)) {
            gen[w].next = m->order[w];
            gen[w].next_new = 1;
        }
}

int main(void)
{
    motion_t m;
    char line[200];
    uint64_t now_ms = 0, stall_until = 0;
    motion_init(&m, 0);
    for (uint8_t w = 0; w < 2; w++) {
        stepgen_init(&gen[w]);
        next_match[w] = stepgen_start(&gen[w]) + w * (STEP_CHUNK / 2u);
        dir_pin[w] = gen[w].dir;
    }
    while (fgets(line, sizeof line, stdin)) {
        uint64_t t;
        char cmd[16];
        int en;
        long rr, rl, acc, ms;
        if (sscanf(line, "%" SCNu64 " %15s", &t, cmd) != 2)
            continue;
        for (; now_ms < t; now_ms++) {          /* the main loop, once per ms */
            run_timer_until(now_ms * TICKS_PER_MS);
            if (now_ms >= stall_until)
                give_orders(&m, motion_plan(&m, (uint32_t)now_ms));
        }
        run_timer_until(now_ms * TICKS_PER_MS);
        if (!strcmp(cmd, "set") && sscanf(line, "%*u %*s %d %ld %ld %ld", &en, &rr, &rl, &acc) == 4)
            give_orders(&m, motion_set(&m, (uint8_t)en, (int32_t)rr, (int32_t)rl,
                                       (uint16_t)acc));
        else if (!strcmp(cmd, "stall") && sscanf(line, "%*u %*s %ld", &ms) == 1)
            stall_until = now_ms + (uint64_t)ms;
        else if (!strcmp(cmd, "end"))
            break;
    }
    for (uint8_t w = 0; w < 2; w++)
        printf("C %u %" PRId32 "\n", w, gen[w].steps);
    return 0;
}
