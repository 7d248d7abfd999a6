/* Cost of the main loop's work on the ATmega2560, for benchmarks/bench_firmware.py: runs the
 * link endpoint through a whole session with itself (it plays the host with the same C
 * crypto) and times each step with the board's clock (4 us resolution, 64 cycles), then
 * prints one line on USART0: "cost name=cycles ...". Not a firmware image. */
#include <avr/io.h>
#include <util/atomic.h>

#include "board.h"
#include "ccm.h"
#include "cobs.h"
#include "link.h"
#include "motion.h"

static link_t lk;
static const link_robot_t ROBOT = {200, 8, 3300, 9000, 200, 4000, 2000, 2, 0};

static uint32_t cycles(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        t = board_millis() * 16000UL + (uint32_t)TCNT0 * 64UL;
        if (TIFR0 & _BV(OCF0A))             /* the ms tick is pending */
            t += 16000UL;
    }
    return t;
}

static void put32(uint8_t *p, uint32_t v)
{
    for (uint8_t i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

/* seal a host -> MCU packet and feed its wire frame; returns the cycles of link_rx */
static uint32_t feed(uint8_t type, uint16_t ctr, const uint8_t *body, uint8_t n,
                     const uint8_t *key, const uint8_t *iv, uint8_t hello)
{
    uint8_t pk[LINK_MAX_PACKET], wire[LINK_MAX_WIRE], nonce[13];
    aes128_ctx_t c;
    uint8_t i, len;
    uint32_t t0;
    pk[0] = LINK_VERSION;
    pk[1] = type;
    pk[2] = (uint8_t)ctr;
    pk[3] = (uint8_t)(ctr >> 8);
    for (i = 0; i < n; i++)
        pk[4 + i] = body[i];
    aes128_init(&c, key);
    nonce[0] = hello ? 0x02 : 0x00;
    for (i = 0; i < 12; i++)
        nonce[1 + i] = 0;
    if (hello) {
        for (i = 0; i < 8; i++)
            nonce[1 + i] = body[i];
        ccm_seal(&c, nonce, 13, pk, 4, pk + 4, 0, pk + 4, pk + 4 + n, 4);
    } else {
        put32(nonce + 1, ctr);
        for (i = 0; i < 8; i++)
            nonce[5 + i] = iv[i];
        ccm_seal(&c, nonce, 13, pk, 4, pk + 4, n, pk + 4, pk + 4 + n, 4);
    }
    len = cobs_encode(pk, (uint8_t)(4 + n + 4), wire);
    wire[len++] = 0;
    t0 = cycles();
    link_rx(&lk, wire, len, board_millis());
    return cycles() - t0;
}

static uint8_t put_num(uint8_t *out, uint8_t at, const char *name, uint32_t v)
{
    char digits[11];
    uint8_t n = 0;
    while (*name)
        out[at++] = (uint8_t)*name++;
    out[at++] = '=';
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n)
        out[at++] = (uint8_t)digits[--n];
    out[at++] = ' ';
    return at;
}

int main(void)
{
    static const uint8_t key[32] = {7, 1, 4, 1, 5, 9, 2, 6, 5, 3, 5, 8, 9, 7, 9, 3,
                                    2, 3, 8, 4, 6, 2, 6, 4, 3, 3, 8, 3, 2, 7, 9, 5};
    uint8_t body[13], frame[LINK_MAX_WIRE], line[160], at = 0;
    uint8_t iv[8], h2m[16], i;
    uint16_t ir[8] = {100, 200, 300, 400, 500, 600, 700, 800};
    uint32_t t0, t_init, t_aes, t_hello, t_config, t_cmd, t_tele, t_hb, t_plan;
    aes128_ctx_t c;
    motion_t m;

    board_init();
    t0 = cycles();
    link_init(&lk, key, 1, &ROBOT);
    t_init = cycles() - t0;
    board_wdt_reset();
    aes128_init(&c, key);
    t0 = cycles();
    for (i = 0; i < 16; i++)
        aes128_encrypt(&c, body, body);
    t_aes = (cycles() - t0) / 16u;

    for (i = 0; i < 8; i++)
        body[i] = (uint8_t)(0xA0 + i);                          /* host_nonce */
    t_hello = feed(LINK_HELLO, 0, body, 8, lk.k_hello, iv, 1);
    board_wdt_reset();
    while (link_tx_pop(&lk, frame))
        ;
    for (i = 0; i < 16; i++)
        h2m[i] = lk.pending_keys[i];
    for (i = 0; i < 8; i++)
        iv[i] = lk.pending_keys[32 + i];
    body[0] = 250; body[1] = 0; body[2] = 67; body[3] = 0;      /* SESSION_CONFIG */
    body[4] = (uint8_t)3055; body[5] = 3055 >> 8; body[6] = (uint8_t)1019; body[7] = 1019 >> 8;
    t_config = feed(LINK_SESSION_CONFIG, 0, body, 8, h2m, iv, 0);
    body[0] = LINK_CMD_ENABLE;                                 /* COMMAND */
    put32(body + 1, 3055000UL);
    put32(body + 5, (uint32_t)-1000000L);
    put32(body + 9, board_millis() + 100u);
    t_cmd = feed(LINK_COMMAND, 1, body, 13, h2m, iv, 0);
    put32(body, 1234);                                          /* HEARTBEAT */
    t_hb = feed(LINK_HEARTBEAT, 2, body, 4, h2m, iv, 0);
    t0 = cycles();
    link_send_telemetry(&lk, board_millis(), 1000, -1000, 5, 0, ir);
    t_tele = cycles() - t0;
    motion_init(&m, 0);
    motion_set(&m, 1, 3055000L, -1000000L, 2000);
    t0 = cycles();
    for (i = 0; i < 16; i++)
        motion_plan(&m, (uint32_t)(i + 1) * 2u);
    t_plan = (cycles() - t0) / 16u;

    at = put_num(line, at, "cost", lk.have_session);
    at = put_num(line, at, "init", t_init);
    at = put_num(line, at, "aes", t_aes);
    at = put_num(line, at, "hello", t_hello);
    at = put_num(line, at, "config", t_config);
    at = put_num(line, at, "command", t_cmd);
    at = put_num(line, at, "heartbeat", t_hb);
    at = put_num(line, at, "telemetry", t_tele);
    at = put_num(line, at, "plan", t_plan);
    line[at - 1] = '\n';
    for (;;) {
        board_wdt_reset();
        board_uart_write(line, at);
        for (uint16_t k = 0; k < 500; k++)
            board_delay_us(1000);
    }
}
