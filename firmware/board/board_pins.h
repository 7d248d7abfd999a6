/* Pins and vectors of both boards (the lead's contract; docs/firmware.md has the tables). */
#ifndef CP_BOARD_PINS_H
#define CP_BOARD_PINS_H

#include <avr/io.h>

#if defined(__AVR_ATmega2560__)
/* Arduino Mega 2560: the robot */
#define BOARD_UART_RX_vect USART0_RX_vect
#define BOARD_UART_UDRE_vect USART0_UDRE_vect
#define SPI_DDR DDRB
#define SPI_SS_BIT PB0              /* = NRF CSN (D53): an output keeps the SPI master */
#define SPI_SCK_BIT PB1             /* D52 */
#define SPI_MOSI_BIT PB2            /* D51 */
#define NRF_CSN_PORT PORTB
#define NRF_CSN_BIT PB0
#define NRF_CE_DDR DDRL
#define NRF_CE_PORT PORTL
#define NRF_CE_BIT PL0              /* D49 */
#define NRF_IRQ_PORT PORTE
#define NRF_IRQ_PIN PINE
#define NRF_IRQ_BIT PE4             /* D2, INT4, active low */
#define STEP_DDR DDRB
#define STEP_R_BIT PB5              /* D11, OC1A */
#define STEP_L_BIT PB6              /* D12, OC1B */
#define MOTOR_DDR DDRA
#define MOTOR_PORT PORTA
#define DIR_R_BIT PA1               /* D23 */
#define DIR_L_BIT PA3               /* D25 */
#define EN_BIT PA4                  /* D26, active low, both drivers */
#define LED_BIT PB7                 /* D13 */
#elif defined(__AVR_ATmega328P__)
/* Arduino Uno / Nano: the dongle */
#define BOARD_UART_RX_vect USART_RX_vect
#define BOARD_UART_UDRE_vect USART_UDRE_vect
#define SPI_DDR DDRB
#define SPI_SS_BIT PB2              /* = NRF CSN (D10) */
#define SPI_SCK_BIT PB5             /* D13 */
#define SPI_MOSI_BIT PB3            /* D11 */
#define NRF_CSN_PORT PORTB
#define NRF_CSN_BIT PB2
#define NRF_CE_DDR DDRB
#define NRF_CE_PORT PORTB
#define NRF_CE_BIT PB1              /* D9 */
#define NRF_IRQ_PORT PORTD
#define NRF_IRQ_PIN PIND
#define NRF_IRQ_BIT PD2             /* D2, INT0, active low */
#else
#error "board_pins.h: build for the atmega2560 (base) or the atmega328p (dongle)"
#endif

void board_avr_init(void);
void board_motor_cutoff(void);      /* base: called by the ms ISR at the motor deadline */

#endif
