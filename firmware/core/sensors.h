/* Sensor readings -> telemetry fields, and the sensor faults (portable).
 *
 * Gyro: the main loop reads the MPU-6050's GYRO_ZOUT every SENSORS_GYRO_PERIOD_MS and adds
 * the raw value here; each TELEMETRY carries the mean since the previous one, converted to
 * units of SENSORS_GYRO_LSB_URADS (reported in ROBOT_INFO as gyro_lsb_urads), rounded half
 * away from zero. + = counter-clockwise seen from above (REP 103): the MPU-6050 mounted
 * Z up reads + for that turn already.
 *
 * IR: the main loop converts ADC0..7 round robin (one conversion of 104 us at a time) and adds
 * each reading here; each TELEMETRY carries the mean of each channel since the previous one
 * (rounded to nearest), or the last reading if no new one came. Channel i is sensor i of
 * chaos_patrol.ranging.SENSOR_NAMES (ADC0 front_left ... ADC7 left_front).
 *
 * Faults are conditions: a cause that is present raises the fault (the link reports it once
 * and keeps its active bit until a CLEAR_FAULTS command); the status bits GYRO_ERROR and
 * IR_ERROR follow the cause itself and go back to 0 when it is gone.
 *   GYRO: SENSORS_GYRO_FAIL_LIMIT consecutive failed reads (TWI error or a wrong
 *         WHO_AM_I at (re)initialisation); the main loop re-initialises the chip every
 *         SENSORS_GYRO_RETRY_MS while it is failing. Detail = the TWI status of the failure.
 *   IR:   a channel above SENSORS_IR_MAX_VALID (3.5 V: more than any GP2Y0A21 gives, so a
 *         short to 5 V or an open input pulled up) for SENSORS_IR_FAULT_MS. Detail = channel.
 */
#ifndef CP_SENSORS_H
#define CP_SENSORS_H

#include <stdint.h>

#define SENSORS_N_IR 8u
#define SENSORS_GYRO_PERIOD_MS 4u
#define SENSORS_GYRO_LSB_URADS 200u         /* i16 covers +-6.55 rad/s > +-250 deg/s */
#define SENSORS_GYRO_FAIL_LIMIT 3u
#define SENSORS_GYRO_RETRY_MS 500u
#define SENSORS_IR_MAX_VALID 717u           /* 3.5 V of 5 V in 10 bits */
#define SENSORS_IR_FAULT_MS 200u

/* fault causes (sensors_take_fault) */
#define SENSORS_FAULT_NONE 0u
#define SENSORS_FAULT_GYRO 4u               /* = FAULT code GYRO of docs/protocol.md */
#define SENSORS_FAULT_IR 5u                 /* = FAULT code IR */

/* status bits the sensors own (docs/protocol.md TELEMETRY status) */
#define SENSORS_STATUS_GYRO_ERROR 0x40u
#define SENSORS_STATUS_IR_ERROR 0x80u

typedef struct {
    int32_t gyro_sum;
    uint16_t gyro_n;
    uint8_t gyro_fails;                     /* consecutive failed reads */
    uint8_t gyro_err;                       /* TWI status of the last failure */
    uint32_t ir_sum[SENSORS_N_IR];
    uint8_t ir_n[SENSORS_N_IR];
    uint16_t ir_last[SENSORS_N_IR];
    uint32_t ir_high_since[SENSORS_N_IR];   /* ms the channel went implausibly high */
    uint8_t ir_high;                        /* bit per channel: above the valid range */
    uint8_t ir_bad;                         /* bit per channel: high for long enough */
} sensors_t;

void sensors_init(sensors_t *s);

/* a gyro read: err = 0 and the raw GYRO_ZOUT, or the TWI error */
void sensors_gyro(sensors_t *s, uint8_t err, int16_t raw);
uint8_t sensors_gyro_failing(const sensors_t *s);

/* an ADC reading of channel ch (0..7) at ms `now` */
void sensors_ir(sensors_t *s, uint8_t ch, uint16_t value, uint32_t now);

/* Telemetry fields: the mean yaw rate [SENSORS_GYRO_LSB_URADS] and the 8 IR readings since
 * the previous call; both restart their means. */
int16_t sensors_take_gyro(sensors_t *s);
void sensors_take_ir(sensors_t *s, uint16_t out[SENSORS_N_IR]);

/* GYRO_ERROR / IR_ERROR status bits now */
uint8_t sensors_status(const sensors_t *s);

/* A present fault cause to raise, or SENSORS_FAULT_NONE; *detail gets its detail. Causes are
 * returned in turn (gyro, then each IR channel), so raising all present ones takes one
 * call per cause; the link ignores a raise of a fault that is already active. */
uint8_t sensors_fault(const sensors_t *s, uint8_t *index, int16_t *detail);

#endif
