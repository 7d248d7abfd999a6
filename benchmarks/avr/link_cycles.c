/* AVR cost of the link's crypto on an ATmega2560 at 16 MHz, run under simavr by
 * benchmarks/bench_link.py: Timer1 counts CPU cycles (prescaler 1, overflows counted), and
 * the results go out on USART0 as "name cycles" lines. Not firmware: a benchmark harness. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>

#include "aes128.h"
#include "ccm.h"
#include "hkdf.h"
#include "link.h"

static volatile uint16_t overflows;

ISR(TIMER1_OVF_vect)
{
    overflows++;
}

static void start(void)
{
    cli();
    TCCR1B = 0;
    TCNT1 = 0;
    overflows = 0;
    TIFR1 = _BV(TOV1);
    TIMSK1 = _BV(TOIE1);
    TCCR1B = _BV(CS10);
    sei();
}

static uint32_t stop(void)
{
    uint16_t t;
    cli();
    t = TCNT1;                   /* read while running: simavr derives it from the clock */
    TCCR1B = 0;
    if ((TIFR1 & _BV(TOV1)) && t < 0x8000)
        overflows++;             /* an overflow that the ISR has not counted yet */
    sei();
    return ((uint32_t)overflows << 16) | t;
}

static void put(char c)
{
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    UDR0 = (uint8_t)c;
}

static void report(const char *name, uint32_t cycles)
{
    char buf[12];
    int8_t i = 0;
    while (*name)
        put(*name++);
    put(' ');
    do {
        buf[i++] = (char)('0' + cycles % 10);
        cycles /= 10;
    } while (cycles);
    while (i)
        put(buf[--i]);
    put('\n');
}

static uint8_t key[32], pk[32], out[32], tag[4], okm[40];
static aes128_ctx_t ctx;
static link_t link;

int main(void)
{
    uint8_t nonce[13] = {0}, i;
    uint32_t c;
    UBRR0 = 0;
    UCSR0B = _BV(TXEN0);
    for (i = 0; i < 32; i++) {
        key[i] = i;
        pk[i] = (uint8_t)(3 * i);
    }
    start(); aes128_init(&ctx, key); c = stop(); report("aes128_init", c);
    start(); aes128_encrypt(&ctx, pk, out); c = stop(); report("aes128_block", c);
    start(); ccm_seal(&ctx, nonce, 13, pk, 4, pk + 4, 13, out, tag, 4); c = stop();
    report("ccm_seal_command", c);
    start(); ccm_open(&ctx, nonce, 13, pk, 4, out, 13, out, tag, 4); c = stop();
    report("ccm_open_command", c);
    start(); ccm_seal(&ctx, nonce, 13, pk, 4, pk + 4, 22, out, tag, 4); c = stop();
    report("ccm_seal_telemetry", c);
    start(); ccm_open(&ctx, nonce, 13, pk, 4, out, 22, out, tag, 4); c = stop();
    report("ccm_open_telemetry", c);
    start(); hkdf_sha256(pk, 16, key, 32, pk, 28, okm, 40); c = stop();
    report("hkdf_session_keys", c);
    start(); hkdf_sha256(0, 0, key, 32, pk, 26, okm, 16); c = stop();
    report("hkdf_hello_key", c);
    {
        link_robot_t r = {200, 8, 3300, 9000, 1000, 3056, 1019, 2, 0};
        start(); link_init(&link, key, 1, &r); c = stop(); report("link_init", c);
        report("sizeof_link_t", sizeof link);
    }
    report("done", 0);
    cli();
    for (;;)
        ;
}
