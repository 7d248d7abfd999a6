/* The board layer: the only code that touches registers.
 *
 * board_atmega2560.c implements it for the robot (images `base` and `base_usb`),
 * board_atmega328p.c for the laptop-side dongle (image `dongle`); the functions marked
 * "base" exist only on the ATmega2560. Pins: docs/firmware.md (the lead's contract).
 * Everything else (firmware/core/, firmware/app/) is portable C99.
 */
#ifndef CP_BOARD_H
#define CP_BOARD_H

#include <stdint.h>

#include "stepper.h"

#define BOARD_UART_BAUD 9600UL

/* board_uart_getc(): no byte waiting, or the byte at this place was lost (framing error,
 * data overrun in the UART, or the receive ring was full). */
#define BOARD_UART_NONE (-1)
#define BOARD_UART_LOST (-2)

/* Reset causes (board_reset_cause()). */
#define BOARD_RESET_POWER 0x01
#define BOARD_RESET_EXTERNAL 0x02
#define BOARD_RESET_BROWNOUT 0x04
#define BOARD_RESET_WATCHDOG 0x08

typedef struct {
    uint16_t framing;       /* bytes with a framing error (wrong baud rate, noise, break) */
    uint16_t overrun;       /* bytes the UART lost because the ISR was late */
    uint16_t ring_full;     /* bytes dropped because the main loop did not read in time */
} board_uart_errors_t;

void board_init(void);              /* clocks, pins (drivers disabled), UART, SPI, timers */
uint8_t board_reset_cause(void);    /* BOARD_RESET_* bits of the last reset */
uint32_t board_millis(void);        /* ms since boot (Timer0), wraps after 49 days */
void board_delay_us(uint16_t us);   /* busy wait on Timer1 (2 MHz), us <= 30000 */
void board_wdt_reset(void);         /* the AVR hardware watchdog (lock-up guard) */
uint8_t board_entropy(void);        /* a byte of timer jitter, to be mixed (not uniform) */

/* USART0, 9600 8N1, interrupt driven */
int16_t board_uart_getc(void);
uint8_t board_uart_tx_free(void);
uint8_t board_uart_write(const uint8_t *p, uint8_t n);   /* all or nothing; 1 = queued */
uint8_t board_uart_tx_idle(void);
void board_uart_errors(board_uart_errors_t *out);

/* NRF24L01 on the hardware SPI (master, mode 0, 4 MHz) */
uint8_t board_spi_xfer(uint8_t out);
void board_nrf_csn(uint8_t level);
void board_nrf_ce(uint8_t level);
uint8_t board_nrf_irq(void);        /* 1 while the (active-low) IRQ line is asserted */

/* EEPROM */
void board_eeprom_read(uint16_t addr, uint8_t *p, uint8_t n);
void board_eeprom_write(uint16_t addr, const uint8_t *p, uint8_t n);

/* base: the status LED (PB7, D13) */
void board_led(uint8_t on);

/* base: steppers on Timer1 (OC1A right, OC1B left), DIR PA1 / PA3, EN PA4 */
void board_steppers_enable(uint8_t on);
void board_step_order(uint8_t wheel, const step_order_t *o);   /* 0 right, 1 left */
int32_t board_step_count(uint8_t wheel);
uint8_t board_steps_idle(void);     /* both generators stopped, STEP pins low */
/* base: backstop of the command watchdog. After board_motor_deadline(t), the ms interrupt
 * disables the drivers and stops the pulses itself once the clock passes t, unless
 * board_motor_deadline() moved t on or board_motor_disarm() was called. */
void board_motor_deadline(uint32_t ms);
void board_motor_disarm(void);

/* base: ADC, AVCC reference, 125 kHz ADC clock (104 us per conversion) */
void board_adc_start(uint8_t channel);  /* ADC0..7, or 0x1E: the 1.1 V bandgap */
int16_t board_adc_result(void);     /* -1 while converting */

/* base: TWI master at 400 kHz; 0 = ok, else the TWI status that failed */
uint8_t board_twi_write(uint8_t addr, uint8_t reg, uint8_t value);
uint8_t board_twi_read(uint8_t addr, uint8_t reg, uint8_t *p, uint8_t n);

#endif
