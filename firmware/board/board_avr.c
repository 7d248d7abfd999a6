/* The part of the board layer both MCUs share: USART0, Timer0 ms clock, Timer1 time base,
 * SPI master, EEPROM, reset cause, hardware watchdog, entropy. Pins: board_pins.h. */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "board.h"
#include "board_pins.h"

#if defined(__AVR_ATmega2560__)
#define RX_RING 256u        /* 266 ms of input at 9600 baud: more than a HELLO's 78 ms */
#else
#define RX_RING 64u         /* the dongle's main loop never blocks */
#endif
#define TX_RING 128u        /* four frames of output */

static volatile uint16_t rx_ring[RX_RING];     /* bytes, or BOARD_UART_LOST as 0xFFFE */
static volatile uint8_t rx_head, rx_tail;        /* RX_RING <= 256 */
static volatile uint8_t tx_ring[TX_RING];
static volatile uint8_t tx_head, tx_tail;
static volatile uint32_t millis;
static volatile uint8_t pool;                   /* entropy pool: timer at each input byte */
static volatile board_uart_errors_t uart_err;
static uint8_t reset_cause __attribute__((section(".noinit")));   /* set before .bss is cleared */

/* Before main(): keep the watchdog from resetting us again after a watchdog reset. */
void board_early_init(void) __attribute__((naked, used, section(".init3")));
void board_early_init(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

uint8_t board_reset_cause(void)
{
    uint8_t c = 0;
    if (reset_cause & _BV(PORF))
        c |= BOARD_RESET_POWER;
    if (reset_cause & _BV(EXTRF))
        c |= BOARD_RESET_EXTERNAL;
    if (reset_cause & _BV(BORF))
        c |= BOARD_RESET_BROWNOUT;
    if (reset_cause & _BV(WDRF))
        c |= BOARD_RESET_WATCHDOG;
    return c;
}

void board_avr_init(void)
{
    /* USART0 9600 8N1: UBRR = 16e6 / (16 * 9600) - 1 = 103 (9615 baud, +0.16 %) */
    UBRR0 = (uint16_t)(F_CPU / (16UL * BOARD_UART_BAUD) - 1UL);
    UCSR0A = 0;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXCIE0) | _BV(RXEN0) | _BV(TXEN0);
    /* Timer0: CTC at 1 kHz (16 MHz / 64 / 250) */
    TCCR0A = _BV(WGM01);
    OCR0A = 249;
    TCCR0B = _BV(CS01) | _BV(CS00);
    TIMSK0 = _BV(OCIE0A);
    /* Timer1: free running at 2 MHz (the steppers' compares on the base, delays) */
    TCCR1A = 0;
    TCCR1B = _BV(CS11);
    /* SPI master, mode 0, 16 MHz / 4 = 4 MHz (the NRF24L01 takes up to 10 MHz) */
    SPCR = _BV(SPE) | _BV(MSTR);
    SPSR = 0;
    wdt_enable(WDTO_250MS);
    sei();
}

#if defined(__AVR_ATmega2560__)
static volatile uint32_t motor_deadline;
static volatile uint8_t motor_armed;

void board_motor_deadline(uint32_t ms)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        motor_deadline = ms;
        motor_armed = 1;
    }
}

void board_motor_disarm(void)
{
    motor_armed = 0;
}
#endif

ISR(TIMER0_COMPA_vect)      /* ~60 cycles every ms */
{
    millis++;
#if defined(__AVR_ATmega2560__)
    /* the watchdog's backstop: the main loop checks the command watchdog too, but it can be
     * busy for tens of ms (a handshake's key derivation); this stops the drivers on time
     * whatever the main loop is doing */
    if (motor_armed && (int32_t)(millis - motor_deadline) > 0) {
        motor_armed = 0;
        board_motor_cutoff();
    }
#endif
}

uint32_t board_millis(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = millis; }
    return t;
}

/* TCNT1 with interrupts off: its 16-bit read goes through the TEMP register that the step
 * handlers' OCR1x writes also use, so an interrupt between the two byte reads would corrupt it */
static uint16_t tcnt1(void)
{
    uint16_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = TCNT1; }
    return t;
}

void board_delay_us(uint16_t us)
{
    uint16_t start = tcnt1();
    uint16_t ticks = (uint16_t)(us * 2u);
    while ((uint16_t)(tcnt1() - start) < ticks)
        ;
}

void board_wdt_reset(void)
{
    wdt_reset();
}

uint8_t board_entropy(void)
{
    uint8_t t = TCNT1L;
    uint8_t e;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        e = (uint8_t)(pool ^ t ^ TCNT0);
        pool = (uint8_t)((pool << 1) | (pool >> 7));
    }
    return e;
}

/* ---- USART0 ---------------------------------------------------------------------- */

static void rx_push(uint16_t v)
{
    uint8_t next = (uint8_t)((rx_head + 1u) % RX_RING);
    if (next == rx_tail) {          /* full: mark the hole in the last slot */
        uart_err.ring_full++;
        rx_ring[(uint8_t)((rx_head + RX_RING - 1u) % RX_RING)] = 0xFFFEu;
        return;
    }
    rx_ring[rx_head] = v;
    rx_head = next;
}

ISR(BOARD_UART_RX_vect)     /* worst case ~90 cycles per byte (1 ms apart at 9600) */
{
    uint8_t status = UCSR0A;
    uint8_t c = UDR0;
    pool = (uint8_t)(pool ^ TCNT1L ^ c);
    if (status & _BV(FE0)) {        /* the byte is garbage: only its place is kept */
        uart_err.framing++;
        rx_push(0xFFFEu);
        return;
    }
    if (status & _BV(DOR0)) {       /* a byte was lost before this one */
        uart_err.overrun++;
        rx_push(0xFFFEu);
    }
    rx_push(c);
}

int16_t board_uart_getc(void)
{
    uint16_t v;
    if (rx_tail == rx_head)
        return BOARD_UART_NONE;
    v = rx_ring[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) % RX_RING);
    return v == 0xFFFEu ? BOARD_UART_LOST : (int16_t)v;
}

ISR(BOARD_UART_UDRE_vect)   /* ~40 cycles per byte */
{
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_ring[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) % TX_RING);
}

uint8_t board_uart_tx_free(void)
{
    uint8_t used = (uint8_t)((tx_head + TX_RING - tx_tail) % TX_RING);
    return (uint8_t)(TX_RING - 1u - used);
}

uint8_t board_uart_write(const uint8_t *p, uint8_t n)
{
    if (board_uart_tx_free() < n)
        return 0;
    while (n--) {
        tx_ring[tx_head] = *p++;
        tx_head = (uint8_t)((tx_head + 1u) % TX_RING);
    }
    UCSR0B |= _BV(UDRIE0);
    return 1;
}

uint8_t board_uart_tx_idle(void)
{
    return tx_tail == tx_head && (UCSR0A & _BV(TXC0));
}

void board_uart_errors(board_uart_errors_t *out)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        out->framing = uart_err.framing;
        out->overrun = uart_err.overrun;
        out->ring_full = uart_err.ring_full;
    }
}

/* ---- SPI and the NRF24L01 pins ------------------------------------------------------ */

uint8_t board_spi_xfer(uint8_t out)
{
    SPDR = out;
    while (!(SPSR & _BV(SPIF)))
        ;
    return SPDR;
}

void board_nrf_csn(uint8_t level)
{
    if (level)
        NRF_CSN_PORT |= _BV(NRF_CSN_BIT);
    else
        NRF_CSN_PORT &= (uint8_t)~_BV(NRF_CSN_BIT);
}

void board_nrf_ce(uint8_t level)
{
    if (level)
        NRF_CE_PORT |= _BV(NRF_CE_BIT);
    else
        NRF_CE_PORT &= (uint8_t)~_BV(NRF_CE_BIT);
}

uint8_t board_nrf_irq(void)
{
    return !(NRF_IRQ_PIN & _BV(NRF_IRQ_BIT));
}

/* ---- EEPROM ----------------------------------------------------------------------- */

void board_eeprom_read(uint16_t addr, uint8_t *p, uint8_t n)
{
    eeprom_read_block(p, (const void *)addr, n);
}

void board_eeprom_write(uint16_t addr, const uint8_t *p, uint8_t n)
{
    eeprom_update_block(p, (void *)addr, n);
}
