/* Board layer of the dongle (ATmega328P): pins; the rest is board_avr.c. */
#include <avr/io.h>

#include "board.h"
#include "board_pins.h"

void board_init(void)
{
    /* SPI: SCK, MOSI, CSN (= SS) outputs, CSN high; MISO input. CE output low. */
    NRF_CSN_PORT |= _BV(NRF_CSN_BIT);
    SPI_DDR |= _BV(SPI_SCK_BIT) | _BV(SPI_MOSI_BIT) | _BV(SPI_SS_BIT);
    NRF_CE_DDR |= _BV(NRF_CE_BIT);
    NRF_IRQ_PORT |= _BV(NRF_IRQ_BIT);                   /* pull-up on the open IRQ line */
    board_avr_init();
}
