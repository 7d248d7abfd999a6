/* Sensor readings -> telemetry fields, sensor faults; see sensors.h. */
#include "sensors.h"

/* 1 raw LSB of the MPU-6050 at +-250 deg/s = pi / 180 / 131 rad/s = 133.2312 urad/s */
#define GYRO_URAD_NUM 1332312L              /* [1e-4 urad/s per LSB] */
#define GYRO_URAD_DEN (10000L * (int32_t)SENSORS_GYRO_LSB_URADS)

void sensors_init(sensors_t *s)
{
    uint8_t i;
    s->gyro_sum = 0;
    s->gyro_n = 0;
    s->gyro_fails = 0;
    s->gyro_err = 0;
    s->ir_high = 0;
    s->ir_bad = 0;
    for (i = 0; i < SENSORS_N_IR; i++) {
        s->ir_sum[i] = 0;
        s->ir_n[i] = 0;
        s->ir_last[i] = 0;
        s->ir_high_since[i] = 0;
    }
}

void sensors_gyro(sensors_t *s, uint8_t err, int16_t raw)
{
    if (err) {
        s->gyro_err = err;
        if (s->gyro_fails < 0xFF)
            s->gyro_fails++;
        return;
    }
    s->gyro_fails = 0;
    if (s->gyro_n < 0xFFFF) {
        s->gyro_sum += raw;
        s->gyro_n++;
    }
}

uint8_t sensors_gyro_failing(const sensors_t *s)
{
    return s->gyro_fails >= SENSORS_GYRO_FAIL_LIMIT;
}

void sensors_ir(sensors_t *s, uint8_t ch, uint16_t value, uint32_t now)
{
    uint8_t bit = (uint8_t)(1u << ch);
    value &= 0x3FF;
    s->ir_last[ch] = value;
    if (s->ir_n[ch] < 0xFF) {
        s->ir_sum[ch] += value;
        s->ir_n[ch]++;
    }
    if (value > SENSORS_IR_MAX_VALID) {
        if (!(s->ir_high & bit)) {
            s->ir_high |= bit;
            s->ir_high_since[ch] = now;
        } else if ((uint32_t)(now - s->ir_high_since[ch]) >= SENSORS_IR_FAULT_MS) {
            s->ir_bad |= bit;
        }
    } else {
        s->ir_high &= (uint8_t)~bit;
        s->ir_bad &= (uint8_t)~bit;
    }
}

int16_t sensors_take_gyro(sensors_t *s)
{
    /* mean [raw] * GYRO_URAD_NUM / GYRO_URAD_DEN, rounded half away from zero, in 64 bits:
     * the sum of up to 65535 readings of 16 bits times 1332312 needs 52 */
    int64_t num = (int64_t)s->gyro_sum * GYRO_URAD_NUM;
    int64_t den = (int64_t)s->gyro_n * GYRO_URAD_DEN;
    int64_t q;
    s->gyro_sum = 0;
    if (!s->gyro_n)
        return 0;
    s->gyro_n = 0;
    q = (num >= 0 ? num + den / 2 : num - den / 2) / den;
    if (q > INT16_MAX)              /* not 0x7FFF / -0x8000: on AVR int has 16 bits and */
        q = INT16_MAX;              /* -0x8000 is the unsigned 32768 */
    else if (q < INT16_MIN)
        q = INT16_MIN;
    return (int16_t)q;
}

void sensors_take_ir(sensors_t *s, uint16_t out[SENSORS_N_IR])
{
    uint8_t i;
    for (i = 0; i < SENSORS_N_IR; i++) {
        uint8_t n = s->ir_n[i];
        out[i] = n ? (uint16_t)((s->ir_sum[i] + n / 2u) / n) : s->ir_last[i];
        s->ir_sum[i] = 0;
        s->ir_n[i] = 0;
    }
}

uint8_t sensors_status(const sensors_t *s)
{
    uint8_t bits = 0;
    if (sensors_gyro_failing(s))
        bits |= SENSORS_STATUS_GYRO_ERROR;
    if (s->ir_bad)
        bits |= SENSORS_STATUS_IR_ERROR;
    return bits;
}

uint8_t sensors_fault(const sensors_t *s, uint8_t *index, int16_t *detail)
{
    /* *index walks over the causes: 0 the gyro, 1 + i IR channel i */
    uint8_t k;
    for (k = 0; k <= SENSORS_N_IR; k++) {
        uint8_t i = (uint8_t)((*index + k) % (SENSORS_N_IR + 1u));
        if (i == 0 && sensors_gyro_failing(s)) {
            *index = 1;
            *detail = s->gyro_err;
            return SENSORS_FAULT_GYRO;
        }
        if (i && (s->ir_bad & (1u << (i - 1u)))) {
            *index = (uint8_t)((i + 1u) % (SENSORS_N_IR + 1u));
            *detail = (int16_t)(i - 1u);
            return SENSORS_FAULT_IR;
        }
    }
    return SENSORS_FAULT_NONE;
}
