/* The MCU endpoint of link protocol version 2 (docs/protocol.md): framing, handshake,
 * counters, AEAD, command deadline and bounds, the watchdog rule, and the encoding of every
 * message the MCU sends. Portable C99, no malloc, no board headers; the Python twin is
 * chaos_patrol/link/mcu.py (the tests compare them byte for byte).
 *
 * The board layer owns time, randomness and the key: it calls, from the main loop only,
 *
 *   link_init(&l, key_or_NULL, boot_counter, &robot)   once, after reading the EEPROM
 *   link_add_entropy(&l, timer_low_bits)                 whenever jitter is at hand
 *   link_rx_byte(&l, byte, now_ms)                       for every received byte
 *   link_poll(&l, now_ms)                                at least every 5 ms (watchdog)
 *   if (link_telemetry_due(&l, now_ms)) link_send_telemetry(&l, now_ms, ...)
 *   while ((n = link_tx_pop(&l, frame)) != 0) send n bytes of frame (one radio payload)
 *
 * and applies l.enabled / l.rate_r_msps / l.rate_l_msps to the drivers (l.motor_seq changes
 * whenever they change), ramping with l.session.max_step_accel_10. Nothing here runs in an
 * ISR. */
#ifndef CHAOS_PATROL_LINK_H
#define CHAOS_PATROL_LINK_H

#include <stdint.h>
#include "aes128.h"

#define LINK_VERSION 2
#define LINK_MAX_WIRE 32                 /* one NRF24L01 payload, delimiter included */
#define LINK_MAX_BLOCK 31
#define LINK_MAX_PACKET 30
#define LINK_TXQ 4                       /* frames waiting for the UART / radio */

enum link_type {
    LINK_HELLO = 0x01, LINK_COMMAND = 0x02, LINK_HEARTBEAT = 0x03, LINK_SESSION_CONFIG = 0x04,
    LINK_ROBOT_INFO = 0x81, LINK_TELEMETRY = 0x82, LINK_HEARTBEAT_ACK = 0x83, LINK_FAULT = 0x84,
    LINK_CHALLENGE = 0x85, LINK_AUTH_FAIL = 0x86
};

enum link_status_bit {
    LINK_ST_ENABLED = 0x01, LINK_ST_WATCHDOG = 0x02, LINK_ST_FAULT = 0x04,
    LINK_ST_CMD_REFUSED = 0x08, LINK_ST_CONFIGURED = 0x10, LINK_ST_STALL = 0x20,
    LINK_ST_GYRO_ERROR = 0x40, LINK_ST_IR_ERROR = 0x80
};

enum link_fault {
    LINK_F_WATCHDOG = 1, LINK_F_DRIVER = 2, LINK_F_STALL = 3, LINK_F_GYRO = 4, LINK_F_IR = 5,
    LINK_F_RADIO = 6, LINK_F_BAD_COMMAND = 7, LINK_F_VERSION = 8, LINK_F_BROWNOUT = 9,
    LINK_F_BAD_CONFIG = 10
};

#define LINK_CMD_ENABLE 0x01
#define LINK_CMD_CLEAR_FAULTS 0x02

typedef struct {                         /* what the firmware knows of its robot */
    uint16_t steps_per_rev;
    uint8_t microsteps;
    uint16_t wheel_radius_10um;
    uint16_t half_track_10um;
    uint16_t gyro_lsb_urads;
    uint16_t max_step_rate;              /* hard limit [steps/s] */
    uint16_t max_step_accel_10;          /* hard limit [10 steps/s^2] */
    uint8_t fw_major, fw_minor;
} link_robot_t;

typedef struct {                         /* saturating counters (HEARTBEAT_ACK) */
    uint16_t rx_ok, rx_auth, rx_replay, cmd_late, cmd_bad, hellos, sessions, malformed;
    uint16_t tx_dropped;                 /* frames lost because the TX queue was full */
} link_counters_t;

typedef struct {                         /* the confirmed session */
    aes128_ctx_t h2m, m2h;
    uint8_t iv[8];
    uint32_t tx_ctr, rx_last;
    uint16_t watchdog_ms, telemetry_period_ms, max_step_rate, max_step_accel_10;
} link_session_t;

typedef struct {
    /* keys */
    uint8_t key[32];
    uint8_t k_hello[16];
    uint8_t key_ok;
    uint32_t boot_counter;
    uint16_t hello_count;
    uint16_t entropy;
    link_robot_t robot;
    /* sessions: the current one expanded, the pending one as raw keys */
    uint8_t have_session;
    link_session_t session;
    uint8_t have_pending;
    uint8_t pending_keys[40];            /* K_h2m | K_m2h | IV of the pending session */
    uint8_t have_hello_time, have_auth_fail_time;
    uint32_t last_hello_ms, last_auth_fail_ms;
    /* receiver */
    uint8_t rx_buf[LINK_MAX_BLOCK];
    uint8_t rx_len;
    uint8_t rx_hunting;
    /* motors */
    uint8_t enabled;
    int32_t rate_r_msps, rate_l_msps;
    uint8_t motor_seq;
    uint8_t refused;
    uint8_t watchdog_tripped;
    uint8_t have_exec;
    uint32_t last_exec_ms;
    uint32_t last_exec_ctr;
    /* faults and telemetry */
    uint16_t faults_active;
    uint16_t fault_counts[16];
    uint32_t next_telemetry_ms;
    link_counters_t counters;
    /* transmit queue of wire frames */
    uint8_t txq[LINK_TXQ][LINK_MAX_WIRE];
    uint8_t txq_len[LINK_TXQ];
    uint8_t txq_head, txq_count;
} link_t;

void link_init(link_t *l, const uint8_t *key, uint32_t boot_counter, const link_robot_t *robot);
void link_add_entropy(link_t *l, uint16_t value);
void link_rx_byte(link_t *l, uint8_t byte, uint32_t now_ms);
void link_rx(link_t *l, const uint8_t *data, uint16_t n, uint32_t now_ms);
void link_poll(link_t *l, uint32_t now_ms);
uint8_t link_telemetry_due(link_t *l, uint32_t now_ms);
void link_send_telemetry(link_t *l, uint32_t now_ms, int32_t steps_r, int32_t steps_l,
                         int16_t gyro_raw, uint8_t board_bits, const uint16_t ir_adc[8]);
void link_raise_fault(link_t *l, uint8_t code, int16_t detail);
uint8_t link_status(const link_t *l, uint8_t board_bits);
uint8_t link_tx_pop(link_t *l, uint8_t out[LINK_MAX_WIRE]);

/* The 4-byte key check of the EEPROM table (docs/protocol.md section 5). */
void link_key_check(const uint8_t key[32], uint8_t out[4]);

#endif
