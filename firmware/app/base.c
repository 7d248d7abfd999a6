/* Images `base` (BASE_RADIO=1: NRF24L01) and `base_usb` (BASE_RADIO=0: USART0 9600 8N1):
 * the robot's ATmega2560.
 *
 * One main loop, no scheduler; every pass:
 *   1. input: radio payloads or UART bytes into the link endpoint (link_rx*), with the
 *      arrival times' jitter as entropy;
 *   2. the watchdog rule (link_poll) and the motors: what the link wants (enabled, rates)
 *      goes to motion_set(); motion_plan() ramps every 2 ms; new orders go to the ISR;
 *   3. sensors: the gyro every 4 ms, one ADC conversion per ms;
 *   4. faults of the sensors (and, once in the first session, BROWNOUT / RADIO from boot);
 *   5. telemetry when due; the frames the link queued go out (UART ring or radio).
 * The only long step is a HELLO's key derivation; the step pulses, the UART and the
 * watchdog backstop run in interrupts meanwhile (docs/firmware.md).
 */
#include <stdint.h>

#include "board.h"
#include "link.h"
#include "motion.h"
#include "mpu6050.h"
#include "robot_config.h"
#include "sensors.h"
#if BASE_RADIO
#include "nrf24.h"
#endif

/* EEPROM table of docs/protocol.md section 5 */
#define EE_MAGIC 0x000u
#define EE_KEY 0x004u
#define EE_CHECK 0x024u
#define EE_BOOT 0x028u
#define BACKSTOP_MS 2u              /* the ms ISR cuts the motors this long after the rule */
#define BANDGAP_CHANNEL 0x1Eu       /* 1.1 V reference as ADC input */

static const uint8_t EE_MAGIC_VALUE[4] = {0x43, 0x50, 0x4C, 0x32};    /* "CPL2" */

static const link_robot_t ROBOT = {
    ROBOT_STEPS_PER_REV, ROBOT_MICROSTEPS, ROBOT_WHEEL_RADIUS_10UM, ROBOT_HALF_TRACK_10UM,
    SENSORS_GYRO_LSB_URADS, ROBOT_MAX_STEP_RATE, ROBOT_MAX_STEP_ACCEL_10, FW_MAJOR, FW_MINOR};

static link_t lk;
static motion_t motion;
static sensors_t sensors;
#if BASE_RADIO
static nrf24_t radio;
#endif

/* Reads the key from the EEPROM; returns 1 and counts this boot if the table is valid. */
static uint8_t load_key(uint8_t key[32], uint32_t *boot)
{
    uint8_t magic[4], check[4], want[4], b[4], ok = 1, i;
    board_eeprom_read(EE_MAGIC, magic, 4);
    board_eeprom_read(EE_KEY, key, 32);
    board_eeprom_read(EE_CHECK, check, 4);
    for (i = 0; i < 4; i++)
        ok &= magic[i] == EE_MAGIC_VALUE[i];
    if (!ok)
        return 0;
    link_key_check(key, want);
    for (i = 0; i < 4; i++)
        ok &= check[i] == want[i];
    if (!ok)
        return 0;
    board_eeprom_read(EE_BOOT, b, 4);
    *boot = ((uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16)
             | ((uint32_t)b[3] << 24)) + 1u;
    for (i = 0; i < 4; i++)
        b[i] = (uint8_t)(*boot >> (8 * i));
    board_eeprom_write(EE_BOOT, b, 4);       /* before any HELLO is answered */
    return 1;
}

/* Supply voltage [10 mV] from the 1.1 V bandgap measured against AVCC. */
static int16_t supply_10mv(void)
{
    int16_t v = -1;
    for (uint8_t k = 0; k < 3; k++) {        /* the first conversions settle the input */
        board_adc_start(BANDGAP_CHANNEL);
        while ((v = board_adc_result()) < 0)
            ;
    }
    return v > 0 ? (int16_t)(112640L / v) : 0;   /* 1.1 V * 1024 * 100 / ADC */
}

static void apply_motion(uint8_t changed)
{
    for (uint8_t w = 0; w < 2; w++)
        if (changed & (1u << w))
            board_step_order(w, &motion.order[w]);
}

static void sample_gyro(uint32_t now, uint32_t *last_init)
{
    int16_t raw = 0;
    uint8_t err;
    if (sensors_gyro_failing(&sensors)) {
        if ((uint32_t)(now - *last_init) < SENSORS_GYRO_RETRY_MS)
            return;
        *last_init = now;
        err = mpu6050_init();
        if (err) {
            sensors_gyro(&sensors, err, 0);
            return;
        }
    }
    err = mpu6050_read_z(&raw);
    sensors_gyro(&sensors, err, raw);
}

static void send_frames(void)
{
    static uint8_t frame[LINK_MAX_WIRE];
    static uint8_t held;                     /* a popped frame still waiting for room */
    for (;;) {
        if (!held && !(held = link_tx_pop(&lk, frame)))
            return;
#if BASE_RADIO
        if (!nrf24_send(&radio, frame, held, board_millis()))
            return;
#else
        if (!board_uart_write(frame, held))
            return;
#endif
        held = 0;
    }
}

int main(void)
{
    uint8_t key[32];
    uint32_t boot = 0, last_gyro = 0, last_adc = 0, last_gyro_init = 0;
    uint8_t key_ok, seen_seq, adc_ch = 0, fault_index = 0, boot_faults_sent = 0;
    int16_t brownout_detail = -1;
    uint8_t radio_fault = 0;
#if BASE_RADIO
    uint8_t payload[NRF24_MAX_PAYLOAD];
#endif

    board_init();
    if (board_reset_cause() & BOARD_RESET_BROWNOUT)
        brownout_detail = supply_10mv();
    key_ok = load_key(key, &boot);
    board_wdt_reset();
    link_init(&lk, key_ok ? key : 0, boot, &ROBOT);
    for (uint8_t i = 0; i < 32; i++)         /* the link keeps its own copy */
        key[i] = 0;
    board_wdt_reset();
    motion_init(&motion, board_millis());
    sensors_init(&sensors);
    {
        uint8_t err = mpu6050_init();
        if (err)
            sensors_gyro(&sensors, err, 0);
    }
#if BASE_RADIO
    radio_fault = !nrf24_init(&radio);
#endif
    seen_seq = lk.motor_seq;
    board_adc_start(adc_ch);

    for (;;) {
        uint32_t now = board_millis();
        uint8_t changed;
        board_wdt_reset();

        /* 1. input */
#if BASE_RADIO
        uint8_t n = nrf24_poll(&radio, payload, now);
        if (n) {
            link_add_entropy(&lk, (uint16_t)((board_entropy() << 8) | board_entropy()));
            link_rx(&lk, payload, n, now);
        }
#else
        for (uint8_t k = 0; k < 16; k++) {
            int16_t c = board_uart_getc();
            if (c == BOARD_UART_NONE)
                break;
            link_add_entropy(&lk, (uint16_t)((board_entropy() << 8) | board_entropy()));
            /* a lost byte ends the frame in progress: it is dropped by the receiver rules
             * instead of reaching them with a hole */
            link_rx_byte(&lk, c == BOARD_UART_LOST ? 0 : (uint8_t)c, now);
        }
#endif
        now = board_millis();

        /* 2. the watchdog rule, then the motors */
        link_poll(&lk, now);
        changed = 0;
        if (lk.motor_seq != seen_seq) {
            seen_seq = lk.motor_seq;
            changed = motion_set(&motion, lk.enabled, lk.rate_r_msps, lk.rate_l_msps,
                                 lk.session.max_step_accel_10);
            if (motion.enabled)
                board_steppers_enable(1);
        }
        changed |= motion_plan(&motion, now);
        apply_motion(changed);
        if (!motion.enabled && board_steps_idle())
            board_steppers_enable(0);       /* after the last pulse: every counted step ran */
        if (motion.enabled && lk.have_exec)
            board_motor_deadline(lk.last_exec_ms + lk.session.watchdog_ms + BACKSTOP_MS);
        else
            board_motor_disarm();

        /* 3. sensors */
        if ((uint32_t)(now - last_gyro) >= SENSORS_GYRO_PERIOD_MS) {
            last_gyro = now;
            sample_gyro(now, &last_gyro_init);
        }
        if (now != last_adc) {
            int16_t v = board_adc_result();
            if (v >= 0) {
                last_adc = now;
                sensors_ir(&sensors, adc_ch, (uint16_t)v, now);
                adc_ch = (uint8_t)((adc_ch + 1u) % SENSORS_N_IR);
                board_adc_start(adc_ch);
            }
        }

        /* 4. faults */
        if (lk.have_session) {
            int16_t detail;
            uint8_t code = sensors_fault(&sensors, &fault_index, &detail);
            if (code)
                link_raise_fault(&lk, code, detail);
            if (!boot_faults_sent) {
                boot_faults_sent = 1;
                if (brownout_detail >= 0)
                    link_raise_fault(&lk, LINK_F_BROWNOUT, brownout_detail);
                if (radio_fault)
                    link_raise_fault(&lk, LINK_F_RADIO, 0);
            }
        }

        /* 5. telemetry and output */
        if (link_telemetry_due(&lk, now)) {
            uint16_t ir[SENSORS_N_IR];
            uint8_t bits = sensors_status(&sensors);
            int16_t gyro = sensors_take_gyro(&sensors);
            sensors_take_ir(&sensors, ir);
            link_send_telemetry(&lk, now, board_step_count(0), board_step_count(1), gyro, bits,
                                ir);
        }
        send_frames();
        board_led(lk.have_session ? 1 : (uint8_t)((now / (key_ok ? 500u : 100u)) & 1u));
    }
}
