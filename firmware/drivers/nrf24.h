/* NRF24L01 driver on top of the board's SPI and pins (portable; register map with named bits).
 *
 * Settings fixed for both ends of the chaos_patrol link (docs/firmware.md): 1 Mbps, channel
 * 76, 5-byte address NRF24_ADDRESS on pipe 0 (RX and TX: both ends use the same address, so
 * the auto-acks come back on pipe 0), CRC 2 bytes, dynamic payload length, auto-ack on,
 * ARD 500 us, ARC 5, no ack payloads, all three interrupts unmasked. Each end rests as a
 * primary receiver (PRIM_RX = 1, CE high) and turns into a transmitter for one payload at a
 * time. One link frame (<= 32 bytes with its 0x00) = one payload.
 */
#ifndef CP_NRF24_H
#define CP_NRF24_H

#include <stdint.h>

/* commands */
#define NRF_R_REGISTER 0x00
#define NRF_W_REGISTER 0x20
#define NRF_R_RX_PAYLOAD 0x61
#define NRF_W_TX_PAYLOAD 0xA0
#define NRF_FLUSH_TX 0xE1
#define NRF_FLUSH_RX 0xE2
#define NRF_R_RX_PL_WID 0x60
#define NRF_NOP 0xFF

/* registers */
#define NRF_CONFIG 0x00
#define NRF_EN_AA 0x01
#define NRF_EN_RXADDR 0x02
#define NRF_SETUP_AW 0x03
#define NRF_SETUP_RETR 0x04
#define NRF_RF_CH 0x05
#define NRF_RF_SETUP 0x06
#define NRF_STATUS 0x07
#define NRF_OBSERVE_TX 0x08
#define NRF_RX_ADDR_P0 0x0A
#define NRF_TX_ADDR 0x10
#define NRF_RX_PW_P0 0x11
#define NRF_FIFO_STATUS 0x17
#define NRF_DYNPD 0x1C
#define NRF_FEATURE 0x1D

/* bits */
#define NRF_CONFIG_PRIM_RX 0x01
#define NRF_CONFIG_PWR_UP 0x02
#define NRF_CONFIG_CRCO 0x04        /* 2-byte CRC */
#define NRF_CONFIG_EN_CRC 0x08
#define NRF_STATUS_MAX_RT 0x10
#define NRF_STATUS_TX_DS 0x20
#define NRF_STATUS_RX_DR 0x40
#define NRF_FIFO_RX_EMPTY 0x01
#define NRF_FEATURE_EN_DPL 0x04
#define NRF_RF_SETUP_PWR_0DBM 0x06  /* RF_DR_HIGH = RF_DR_LOW = 0: 1 Mbps */

#define NRF24_CHANNEL 76u
#define NRF24_SETUP_RETR 0x15u      /* ARD = 1 (500 us), ARC = 5 */
#define NRF24_MAX_PAYLOAD 32u
#define NRF24_TX_TIMEOUT_MS 10u     /* 6 tries of < 1 ms each; a chip that never answers */
#define NRF24_SW_RETRIES 2u         /* after MAX_RT: retry the payload after a random pause */

extern const uint8_t NRF24_ADDRESS[5];

typedef struct {
    uint16_t tx_ok;         /* payloads acknowledged */
    uint16_t tx_lost;       /* payloads given up after the hardware and software retries */
    uint16_t tx_retries;    /* hardware retransmissions (OBSERVE_TX.ARC_CNT summed) */
    uint16_t rx_ok;         /* payloads received */
    uint16_t rx_bad;        /* payload width reports > 32 (flushed, as the datasheet says) */
    uint8_t present;        /* 1 if the chip read back its configuration at init */
} nrf24_stats_t;

typedef struct {
    uint8_t tx_buf[NRF24_MAX_PAYLOAD];
    uint8_t tx_len;         /* payload waiting for a (software) retry, 0 = none */
    uint8_t busy;           /* 1 while a payload is in the air */
    uint8_t tries;          /* software retries done for tx_buf */
    uint32_t t_start;       /* ms: transmission (or pause) start */
    uint16_t pause_ms;      /* random pause before the next software retry */
    uint32_t t_check;       /* ms: last receive-FIFO check without an IRQ */
    uint8_t rx_more;        /* the receive FIFO held more than the payload just read */
    nrf24_stats_t stats;
} nrf24_t;

/* Configure the chip and start listening; returns 1 if it answered. */
uint8_t nrf24_init(nrf24_t *r);

/* 1 if a payload can be handed over now (nothing in the air, no retry pending). */
uint8_t nrf24_tx_ready(const nrf24_t *r);

/* Start transmitting one payload (1..32 bytes); returns 0 if not ready. */
uint8_t nrf24_send(nrf24_t *r, const uint8_t *p, uint8_t n, uint32_t now_ms);

/* Run the radio: finish a transmission, retry or give up, return to receive. If a payload
 * was received, copy it to `out` (32 bytes) and return its length, else return 0.
 * Call it often (every main-loop pass). */
uint8_t nrf24_poll(nrf24_t *r, uint8_t *out, uint32_t now_ms);

#endif
