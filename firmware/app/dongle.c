/* Image `dongle` (ATmega328P, laptop side): USB-serial 9600 8N1 <-> NRF24L01.
 *
 * A transparent relay of whole frames: the bytes up to a 0x00 that arrive on the serial
 * line go on the air as one payload, and every payload received goes out on the serial
 * line unchanged. It holds no key and checks nothing (the link endpoints do); it only drops
 * what it cannot relay whole: frames longer than a payload, frames in which its UART lost a
 * byte, and frames that find its queues full (docs/firmware.md).
 *
 * Main loop pass: poll the radio (finish a transmission, read a payload), read UART bytes
 * into the frame assembler, hand the oldest queued frame to the radio.
 */
#include <stdint.h>

#include "board.h"
#include "frame.h"
#include "nrf24.h"

#define TX_QUEUE 3u          /* frames waiting for the air: 100 ms of serial input */

static frame_asm_t uplink;  /* serial -> air */
static nrf24_t radio;
static uint8_t queue[TX_QUEUE][FRAME_MAX];
static uint8_t queue_len[TX_QUEUE];
static uint8_t q_head, q_count;
static uint16_t queue_full;  /* frames dropped because the radio was behind */
static uint16_t uart_full;   /* payloads dropped because the serial line was behind */

int main(void)
{
    uint8_t payload[NRF24_MAX_PAYLOAD];
    board_init();
    frame_asm_init(&uplink);
    nrf24_init(&radio);
    for (;;) {
        uint32_t now = board_millis();
        uint8_t n;
        board_wdt_reset();
        n = nrf24_poll(&radio, payload, now);
        if (n && !board_uart_write(payload, n))
            uart_full++;
        for (uint8_t k = 0; k < 8; k++) {       /* bound the pass: the radio needs polling */
            int16_t c = board_uart_getc();
            if (c == BOARD_UART_NONE)
                break;
            n = frame_asm_feed(&uplink, c);
            if (!n)
                continue;
            if (q_count == TX_QUEUE) {
                queue_full++;
                continue;
            }
            uint8_t slot = (uint8_t)((q_head + q_count) % TX_QUEUE);
            for (uint8_t i = 0; i < n; i++)
                queue[slot][i] = uplink.buf[i];
            queue_len[slot] = n;
            q_count++;
        }
        if (q_count && nrf24_tx_ready(&radio)) {
            nrf24_send(&radio, queue[q_head], queue_len[q_head], now);
            q_head = (uint8_t)((q_head + 1u) % TX_QUEUE);
            q_count--;
        }
    }
}
