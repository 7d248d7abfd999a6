/* Host driver of the portable sensor and framing code (core/sensors.c, core/frame.c), for
 * test/test_firmware_core.py. stdin, one command per line:
 *   gyro <err> <raw>           sensors_gyro()
 *   ir <ch> <value> <t_ms>     sensors_ir()
 *   take                       -> "T <gyro> <ir0> ... <ir7> <status>"
 *   fault                      -> "X <code> <detail>" for each present cause, then "X 0 0"
 *   byte <v>                   frame_asm_feed() with v (0..255, or -2 = lost); a completed
 *                              frame -> "M <hex>"
 *   stats                      -> "S <frames> <overlong> <holes>"
 */
#include <stdio.h>
#include <string.h>

#include "frame.h"
#include "sensors.h"

int main(void)
{
    sensors_t s;
    frame_asm_t f;
    char line[200];
    uint8_t fault_index = 0;
    sensors_init(&s);
    frame_asm_init(&f);
    while (fgets(line, sizeof line, stdin)) {
        unsigned a, b;
        int v;
        long t;
        if (sscanf(line, "gyro %u %d", &a, &v) == 2) {
            sensors_gyro(&s, (uint8_t)a, (int16_t)v);
        } else if (sscanf(line, "ir %u %u %ld", &a, &b, &t) == 3) {
            sensors_ir(&s, (uint8_t)a, (uint16_t)b, (uint32_t)t);
        } else if (!strncmp(line, "take", 4)) {
            uint16_t ir[SENSORS_N_IR];
            uint8_t status = sensors_status(&s);
            int16_t g = sensors_take_gyro(&s);
            sensors_take_ir(&s, ir);
            printf("T %d", g);
            for (unsigned i = 0; i < SENSORS_N_IR; i++)
                printf(" %u", ir[i]);
            printf(" %u\n", status);
        } else if (!strncmp(line, "fault", 5)) {
            for (unsigned k = 0; k <= SENSORS_N_IR; k++) {
                int16_t detail = 0;
                uint8_t code = sensors_fault(&s, &fault_index, &detail);
                if (!code)
                    break;
                printf("X %u %d\n", code, detail);
            }
            printf("X 0 0\n");
        } else if (sscanf(line, "byte %d", &v) == 1) {
            uint8_t n = frame_asm_feed(&f, (int16_t)v);
            if (n) {
                printf("M ");
                for (uint8_t i = 0; i < n; i++)
                    printf("%02x", f.buf[i]);
                printf("\n");
            }
        } else if (!strncmp(line, "stats", 5)) {
            printf("S %u %u %u\n", f.stats.frames, f.stats.overlong, f.stats.holes);
        }
    }
    return 0;
}
