/* The MCU endpoint of link protocol version 2; see link.h and docs/protocol.md. */
#include "link.h"
#include "ccm.h"
#include "cobs.h"
#include "hkdf.h"

#define HELLO_MIN_INTERVAL_MS 100u
#define AUTH_FAIL_MIN_INTERVAL_MS 500u
#define COUNTER_LIMIT 0x80000000ul
#define DEADLINE_MAX_AHEAD_MS 250
#define MIC 4
#define HDR 4

static const uint8_t info_hello[] = "chaos_patrol link v2 hello";
static const uint8_t info_session[] = "chaos_patrol link v2 session";
static const uint8_t info_check[] = "chaos_patrol link v2 key check";

static void sat_inc(uint16_t *c)
{
    if (*c != 0xFFFFu)
        (*c)++;
}

static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static uint16_t get16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static void zero(uint8_t *p, uint16_t n)
{
    while (n--)
        *p++ = 0;
}

static void nonce13(uint8_t n[13], uint8_t direction, uint32_t ctr, const uint8_t iv[8])
{
    uint8_t k;
    n[0] = direction;
    put32(n + 1, ctr);
    for (k = 0; k < 8; k++)
        n[5 + k] = iv[k];
}

void link_key_check(const uint8_t key[32], uint8_t out[4])
{
    hkdf_sha256(0, 0, key, 32, info_check, sizeof info_check - 1, out, 4);
}

void link_init(link_t *l, const uint8_t *key, uint32_t boot_counter, const link_robot_t *robot)
{
    uint8_t k;
    zero((uint8_t *)l, sizeof *l);
    l->robot = *robot;
    l->boot_counter = boot_counter;
    if (key) {
        for (k = 0; k < 32; k++)
            l->key[k] = key[k];
        hkdf_sha256(0, 0, l->key, 32, info_hello, sizeof info_hello - 1, l->k_hello, 16);
        l->key_ok = 1;
    }
}

void link_add_entropy(link_t *l, uint16_t value)
{
    uint16_t e = l->entropy;
    l->entropy = (uint16_t)(((uint16_t)(e << 3) | (uint16_t)(e >> 13)) ^ value);
}

/* ------------------------------------------------------------------------- transmit */
static void queue_packet(link_t *l, const uint8_t *packet, uint8_t n)
{
    uint8_t slot, len;
    if (l->txq_count == LINK_TXQ) {
        sat_inc(&l->counters.tx_dropped);
        return;
    }
    slot = (uint8_t)((l->txq_head + l->txq_count) % LINK_TXQ);
    len = cobs_encode(packet, n, l->txq[slot]);
    l->txq[slot][len] = 0;
    l->txq_len[slot] = (uint8_t)(len + 1);
    l->txq_count++;
}

uint8_t link_tx_pop(link_t *l, uint8_t out[LINK_MAX_WIRE])
{
    uint8_t n, k;
    if (!l->txq_count)
        return 0;
    n = l->txq_len[l->txq_head];
    for (k = 0; k < n; k++)
        out[k] = l->txq[l->txq_head][k];
    l->txq_head = (uint8_t)((l->txq_head + 1) % LINK_TXQ);
    l->txq_count--;
    return n;
}

/* Seal body (clear bytes first, then the plaintext) under m2h with the session counter. */
static void send_sealed(link_t *l, const aes128_ctx_t *m2h, const uint8_t iv[8],
                        uint32_t *tx_ctr, uint8_t type, const uint8_t *body, uint8_t clear,
                        uint8_t len)
{
    uint8_t pk[LINK_MAX_PACKET], n[13], k;
    if (*tx_ctr >= COUNTER_LIMIT)
        return;
    pk[0] = LINK_VERSION;
    pk[1] = type;
    put16(pk + 2, (uint16_t)*tx_ctr);
    for (k = 0; k < clear; k++)
        pk[HDR + k] = body[k];
    nonce13(n, 0x01, *tx_ctr, iv);
    ccm_seal(m2h, n, 13, pk, HDR, body + clear, (uint16_t)(len - clear), pk + HDR + clear,
             pk + HDR + len, MIC);
    (*tx_ctr)++;
    queue_packet(l, pk, (uint8_t)(HDR + len + MIC));
}

static void send_session(link_t *l, uint8_t type, const uint8_t *body, uint8_t len)
{
    send_sealed(l, &l->session.m2h, l->session.iv, &l->session.tx_ctr, type, body, 0, len);
}

static void send_fault_frame(link_t *l, const aes128_ctx_t *m2h, const uint8_t iv[8],
                             uint32_t *tx_ctr, uint8_t code, int16_t detail)
{
    uint8_t b[7];
    b[0] = code;
    put16(b + 1, l->faults_active);
    put16(b + 3, l->fault_counts[code]);
    put16(b + 5, (uint16_t)detail);
    send_sealed(l, m2h, iv, tx_ctr, LINK_FAULT, b, 0, 7);
}

void link_raise_fault(link_t *l, uint8_t code, int16_t detail)
{
    uint16_t bit;
    if (code < 1 || code > 16)
        return;
    bit = (uint16_t)(1u << (code - 1));
    if (l->faults_active & bit)
        return;
    l->faults_active |= bit;
    sat_inc(&l->fault_counts[code]);
    if (!l->have_session)
        return;
    send_fault_frame(l, &l->session.m2h, l->session.iv, &l->session.tx_ctr, code, detail);
}

static int16_t clamp16(int32_t v)
{
    return (int16_t)(v > 32767 ? 32767 : v < -32768 ? -32768 : v);
}

uint8_t link_status(const link_t *l, uint8_t board_bits)
{
    uint8_t s = (uint8_t)(board_bits & (LINK_ST_STALL | LINK_ST_GYRO_ERROR | LINK_ST_IR_ERROR));
    if (l->enabled)
        s |= LINK_ST_ENABLED;
    if (l->watchdog_tripped)
        s |= LINK_ST_WATCHDOG;
    if (l->faults_active)
        s |= LINK_ST_FAULT;
    if (l->refused)
        s |= LINK_ST_CMD_REFUSED;
    if (l->have_session)
        s |= LINK_ST_CONFIGURED;
    return s;
}

static void stop_motors(link_t *l)
{
    if (l->enabled || l->rate_r_msps || l->rate_l_msps)
        l->motor_seq++;
    l->enabled = 0;
    l->rate_r_msps = 0;
    l->rate_l_msps = 0;
}

/* ------------------------------------------------------------------------- receive */
static void on_hello(link_t *l, const uint8_t *pk, uint32_t now)
{
    aes128_ctx_t ctx;
    uint8_t n[13], k, salt[16], body[18];
    const uint8_t *host_nonce = pk + HDR;
    int bad = 1;
    if (l->key_ok) {
        aes128_init(&ctx, l->k_hello);
        n[0] = 0x02;
        for (k = 0; k < 8; k++)
            n[1 + k] = host_nonce[k];
        put32(n + 9, 0);
        bad = ccm_open(&ctx, n, 13, pk, HDR, 0, 0, 0, pk + HDR + 8, MIC);
    }
    if (bad) {
        uint8_t af[HDR + 8];
        sat_inc(&l->counters.rx_auth);
        if (l->have_auth_fail_time &&
            (uint32_t)(now - l->last_auth_fail_ms) < AUTH_FAIL_MIN_INTERVAL_MS)
            return;
        l->have_auth_fail_time = 1;
        l->last_auth_fail_ms = now;
        af[0] = LINK_VERSION;
        af[1] = LINK_AUTH_FAIL;
        af[2] = af[3] = 0;
        for (k = 0; k < 8; k++)
            af[HDR + k] = host_nonce[k];
        queue_packet(l, af, HDR + 8);
        return;
    }
    /* while the motors run a HELLO is not acted on: HKDF holds the main loop (and the
     * watchdog) for 72 ms on an AVR, and the real host only says HELLO with its link down */
    if (l->enabled ||
        (l->have_hello_time && (uint32_t)(now - l->last_hello_ms) < HELLO_MIN_INTERVAL_MS)) {
        sat_inc(&l->counters.rx_replay);
        return;
    }
    if (l->hello_count >= 0xFFFFu)           /* mcu_nonce space of this boot used up */
        return;
    l->have_hello_time = 1;
    l->last_hello_ms = now;
    sat_inc(&l->counters.hellos);
    /* mcu_nonce = boot counter | handshake number | jitter; salt = host_nonce | mcu_nonce */
    for (k = 0; k < 8; k++)
        salt[k] = host_nonce[k];
    put32(salt + 8, l->boot_counter);
    put16(salt + 12, l->hello_count);
    put16(salt + 14, l->entropy);
    l->hello_count++;
    hkdf_sha256(salt, 16, l->key, 32, info_session, sizeof info_session - 1, l->pending_keys,
                40);
    l->have_pending = 1;
    for (k = 0; k < 8; k++)
        body[k] = salt[8 + k];
    put32(body + 8, now);
    put16(body + 12, l->robot.max_step_rate);
    put16(body + 14, l->robot.max_step_accel_10);
    body[16] = l->robot.fw_major;
    body[17] = l->robot.fw_minor;
    {
        uint32_t ctr = 0;
        aes128_init(&ctx, l->pending_keys + 16);
        send_sealed(l, &ctx, l->pending_keys + 32, &ctr, LINK_CHALLENGE, body, 8, 18);
    }
}

static void on_session_config(link_t *l, uint8_t *pk, uint32_t now)
{
    aes128_ctx_t ctx;
    uint8_t n[13], b[19], k, field = 0;
    uint16_t wd, tel, rate, acc;
    if (!l->have_pending || get16(pk + 2) != 0) {
        sat_inc(&l->counters.rx_replay);
        return;
    }
    aes128_init(&ctx, l->pending_keys);
    nonce13(n, 0x00, 0, l->pending_keys + 32);
    if (ccm_open(&ctx, n, 13, pk, HDR, pk + HDR, 8, pk + HDR, pk + HDR + 8, MIC)) {
        sat_inc(&l->counters.rx_auth);
        return;
    }
    l->have_pending = 0;
    wd = get16(pk + HDR);
    tel = get16(pk + HDR + 2);
    rate = get16(pk + HDR + 4);
    acc = get16(pk + HDR + 6);
    if (wd < 50 || wd > 300)
        field = 1;
    else if (tel < 20 || tel > 1000)
        field = 2;
    else if (rate < 1 || rate > l->robot.max_step_rate)
        field = 3;
    else if (acc < 1 || acc > l->robot.max_step_accel_10)
        field = 4;
    if (field) {                             /* refused: answer under the pending keys */
        uint32_t ctr = 1;
        aes128_init(&ctx, l->pending_keys + 16);
        sat_inc(&l->fault_counts[LINK_F_BAD_CONFIG]);
        send_fault_frame(l, &ctx, l->pending_keys + 32, &ctr, LINK_F_BAD_CONFIG, field);
        zero(l->pending_keys, 40);
        return;
    }
    /* accepted: the pending session becomes the current one */
    aes128_init(&l->session.h2m, l->pending_keys);
    aes128_init(&l->session.m2h, l->pending_keys + 16);
    for (k = 0; k < 8; k++)
        l->session.iv[k] = l->pending_keys[32 + k];
    zero(l->pending_keys, 40);
    l->session.tx_ctr = 1;
    l->session.rx_last = 0;
    l->session.watchdog_ms = wd;
    l->session.telemetry_period_ms = tel;
    l->session.max_step_rate = rate;
    l->session.max_step_accel_10 = acc;
    l->have_session = 1;
    sat_inc(&l->counters.sessions);
    l->counters.rx_ok = 1;
    stop_motors(l);
    l->refused = 0;
    l->watchdog_tripped = 0;
    l->have_exec = 0;
    l->next_telemetry_ms = now + tel;
    put16(b, wd);
    put16(b + 2, tel);
    put16(b + 4, rate);
    put16(b + 6, acc);
    put16(b + 8, l->robot.steps_per_rev);
    b[10] = l->robot.microsteps;
    b[11] = 8;
    b[12] = 10;
    put16(b + 13, l->robot.wheel_radius_10um);
    put16(b + 15, l->robot.half_track_10um);
    put16(b + 17, l->robot.gyro_lsb_urads);
    send_session(l, LINK_ROBOT_INFO, b, 19);
}

static void refuse(link_t *l, int16_t detail)
{
    sat_inc(&l->counters.cmd_bad);
    l->refused = 1;
    stop_motors(l);
    link_raise_fault(l, LINK_F_BAD_COMMAND, detail);
}

static void on_command(link_t *l, const uint8_t *b, uint32_t ctr, uint32_t now)
{
    uint8_t flags = b[0];
    int32_t r = (int32_t)get32(b + 1), left = (int32_t)get32(b + 5);
    int32_t ahead = (int32_t)(get32(b + 9) - now);
    int32_t lim = 1000 * (int32_t)l->session.max_step_rate;
    if (ahead < 0) {
        sat_inc(&l->counters.cmd_late);
        return;
    }
    if (ahead > DEADLINE_MAX_AHEAD_MS) {
        refuse(l, 1);
        return;
    }
    if (flags & (uint8_t)~(LINK_CMD_ENABLE | LINK_CMD_CLEAR_FAULTS)) {
        refuse(l, 2);
        return;
    }
    if (r > lim || r < -lim || left > lim || left < -lim) {
        refuse(l, 3);
        return;
    }
    l->have_exec = 1;
    l->last_exec_ms = now;
    l->last_exec_ctr = ctr;
    l->watchdog_tripped = 0;
    l->refused = 0;
    l->faults_active &= (uint16_t)~((1u << (LINK_F_WATCHDOG - 1)) |
                                    (1u << (LINK_F_BAD_COMMAND - 1)));
    if (flags & LINK_CMD_CLEAR_FAULTS)
        l->faults_active = 0;
    if (!(flags & LINK_CMD_ENABLE)) {
        r = 0;
        left = 0;
    }
    if (l->enabled != (flags & LINK_CMD_ENABLE) || l->rate_r_msps != r ||
        l->rate_l_msps != left)
        l->motor_seq++;
    l->enabled = (uint8_t)(flags & LINK_CMD_ENABLE);
    l->rate_r_msps = r;
    l->rate_l_msps = left;
}

static void on_packet(link_t *l, uint8_t *pk, uint8_t n, uint32_t now)
{
    uint8_t type, want, len, nc[13];
    uint16_t d;
    uint32_t ctr;
    if (n < HDR || pk[0] != LINK_VERSION) {
        sat_inc(&l->counters.malformed);
        return;
    }
    type = pk[1];
    want = type == LINK_HELLO ? 16 : type == LINK_COMMAND ? 21 : type == LINK_HEARTBEAT ? 12 :
           type == LINK_SESSION_CONFIG ? 16 : 0;
    if (!want || n != want) {
        sat_inc(&l->counters.malformed);
        return;
    }
    if (type == LINK_HELLO) {
        on_hello(l, pk, now);
        return;
    }
    if (type == LINK_SESSION_CONFIG) {
        on_session_config(l, pk, now);
        return;
    }
    if (!l->have_session) {
        sat_inc(&l->counters.rx_auth);
        return;
    }
    d = (uint16_t)(get16(pk + 2) - (uint16_t)l->session.rx_last);
    if (d == 0 || d >= 0x8000u) {            /* not newer: no crypto spent */
        sat_inc(&l->counters.rx_replay);
        return;
    }
    ctr = l->session.rx_last + d;
    len = (uint8_t)(n - HDR - MIC);
    nonce13(nc, 0x00, ctr, l->session.iv);
    if (ccm_open(&l->session.h2m, nc, 13, pk, HDR, pk + HDR, len, pk + HDR, pk + HDR + len,
                 MIC)) {
        sat_inc(&l->counters.rx_auth);
        return;
    }
    l->session.rx_last = ctr;
    sat_inc(&l->counters.rx_ok);
    if (type == LINK_COMMAND) {
        on_command(l, pk + HDR, ctr, now);
    } else {                                 /* HEARTBEAT -> HEARTBEAT_ACK */
        uint8_t b[18];
        b[0] = pk[HDR]; b[1] = pk[HDR + 1]; b[2] = pk[HDR + 2]; b[3] = pk[HDR + 3];
        put32(b + 4, now);
        put16(b + 8, l->counters.rx_ok);
        put16(b + 10, l->counters.rx_auth);
        put16(b + 12, l->counters.rx_replay);
        put16(b + 14, l->counters.cmd_late);
        put16(b + 16, l->counters.cmd_bad);
        send_session(l, LINK_HEARTBEAT_ACK, b, 18);
    }
}

void link_rx_byte(link_t *l, uint8_t byte, uint32_t now_ms)
{
    if (byte != 0) {
        if (l->rx_hunting)
            return;
        if (l->rx_len == LINK_MAX_BLOCK) {   /* overlong: drop up to the next 0x00 */
            sat_inc(&l->counters.malformed);
            l->rx_len = 0;
            l->rx_hunting = 1;
            return;
        }
        l->rx_buf[l->rx_len++] = byte;
        return;
    }
    if (l->rx_hunting) {
        l->rx_hunting = 0;
        return;
    }
    if (l->rx_len) {
        uint8_t pk[LINK_MAX_BLOCK];
        int16_t n = cobs_decode(l->rx_buf, l->rx_len, pk);
        l->rx_len = 0;
        if (n < 0) {
            sat_inc(&l->counters.malformed);
            return;
        }
        on_packet(l, pk, (uint8_t)n, now_ms);
    }
}

void link_rx(link_t *l, const uint8_t *data, uint16_t n, uint32_t now_ms)
{
    uint16_t i;
    for (i = 0; i < n; i++)
        link_rx_byte(l, data[i], now_ms);
}

/* ------------------------------------------------------------------------- time */
void link_poll(link_t *l, uint32_t now_ms)
{
    int32_t elapsed;
    if (!l->have_session || !l->have_exec || l->watchdog_tripped)
        return;
    elapsed = (int32_t)(now_ms - l->last_exec_ms);
    if (elapsed <= (int32_t)l->session.watchdog_ms)
        return;
    l->watchdog_tripped = 1;
    stop_motors(l);
    link_raise_fault(l, LINK_F_WATCHDOG, clamp16(elapsed));
}

uint8_t link_telemetry_due(link_t *l, uint32_t now_ms)
{
    if (!l->have_session || (int32_t)(now_ms - l->next_telemetry_ms) < 0)
        return 0;
    l->next_telemetry_ms += l->session.telemetry_period_ms;
    if ((int32_t)(now_ms - l->next_telemetry_ms) >= 0)
        l->next_telemetry_ms = now_ms + l->session.telemetry_period_ms;
    return 1;
}

void link_send_telemetry(link_t *l, uint32_t now_ms, int32_t steps_r, int32_t steps_l,
                         int16_t gyro_raw, uint8_t board_bits, const uint16_t ir_adc[8])
{
    uint8_t b[22], i;
    if (!l->have_session)
        return;
    b[0] = (uint8_t)now_ms; b[1] = (uint8_t)(now_ms >> 8); b[2] = (uint8_t)(now_ms >> 16);
    b[3] = (uint8_t)steps_r; b[4] = (uint8_t)(steps_r >> 8); b[5] = (uint8_t)(steps_r >> 16);
    b[6] = (uint8_t)steps_l; b[7] = (uint8_t)(steps_l >> 8); b[8] = (uint8_t)(steps_l >> 16);
    put16(b + 9, (uint16_t)gyro_raw);
    b[11] = link_status(l, board_bits);
    for (i = 12; i < 22; i++)
        b[i] = 0;
    for (i = 0; i < 8; i++) {                /* reading i at bits 10i .. 10i + 9, LE */
        uint16_t v = ir_adc[i] > 1023 ? 1023 : ir_adc[i];
        uint8_t bit = (uint8_t)(10 * i), byte = (uint8_t)(12 + (bit >> 3)), sh = bit & 7;
        b[byte] |= (uint8_t)(v << sh);
        b[byte + 1] |= (uint8_t)(v >> (8 - sh));
        if (sh > 6)
            b[byte + 2] |= (uint8_t)(v >> (16 - sh));
    }
    send_session(l, LINK_TELEMETRY, b, 22);
}
