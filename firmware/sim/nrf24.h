/* NRF24L01(+) model at the SPI-command / register level, and the air between chips.
 *
 * Each chip is attached to one simulated AVR (its SPI master, CSN, CE and IRQ pins). The
 * air delivers a payload from one chip to every other chip listening on the same channel,
 * data rate and address, with Enhanced ShockBurst timing: 130 us settling, on-air time
 * from the packet length, auto-ack and auto-retransmit (SETUP_RETR), packet-id
 * de-duplication, 3-deep TX and RX FIFOs and the IRQ pin (RX_DR / TX_DS / MAX_RT unless
 * masked in CONFIG). Loss is drawn per packet (data and ack alike). A non-zero delay
 * models a relaying attacker: the sender is acked at once and the receiver hears the
 * packet `delay` later. Times are in AVR cycles of a common clock (all boards 16 MHz).
 */
#ifndef CP_NRF24_H
#define CP_NRF24_H

#include <stdint.h>
#include <sim_avr.h>

#define NRF_MAX_CHIPS 2
#define NRF_FIFO 3
#define NRF_EVQ 48

typedef struct nrf_packet {
	uint8_t addr[5], aw, ch, rate, crc, dpl, len, pid, no_ack, from, injected;
	uint8_t data[32];
	uint64_t t_start, t_end;
	uint32_t attempt;           /* sender's attempt id, for its ack */
} nrf_packet_t;

typedef struct nrf_event {
	uint64_t when;
	int kind;
	uint32_t tag;
	nrf_packet_t pkt;
} nrf_event_t;

typedef struct nrf_stats {
	uint32_t tx_packets, tx_retransmits, tx_acked, tx_max_rt, tx_no_ack;
	uint32_t rx_stored, rx_duplicates, rx_fifo_full, rx_not_listening, rx_mismatch;
	uint32_t lost_air, collisions, spi_bytes, bad_commands;
} nrf_stats_t;

struct nrf_air;

typedef struct nrf_chip {
	struct nrf_air *air;
	avr_t *avr;
	int index;
	const char *name;
	avr_irq_t *irq_pin;          /* the AVR's IRQ input pin (active low) */
	uint8_t reg[0x20];
	uint8_t rx_addr_p0[5], rx_addr_p1[5], tx_addr[5];
	/* SPI transaction */
	int csn, ce, in_cmd, cmd, nbytes;
	uint8_t buf[33];
	/* FIFOs */
	uint8_t tx_fifo[NRF_FIFO][32], tx_len[NRF_FIFO], tx_noack[NRF_FIFO], tx_n;
	uint8_t rx_fifo[NRF_FIFO][32], rx_len[NRF_FIFO], rx_pipe[NRF_FIFO], rx_n;
	/* radio state */
	uint64_t pwr_ready, rx_ready;  /* cycle when standby / RX mode are reached */
	int tx_busy, tx_tries, tx_pending_start, head_tried, in_timer;
	uint32_t attempt;
	uint8_t pid, last_pid[6], last_len[6], last_data[6][32], last_valid[6];
	/* event queue (this chip's own timeline) */
	nrf_event_t ev[NRF_EVQ];
	int nev;
	nrf_stats_t st;
} nrf_chip_t;

typedef struct nrf_air_log {
	uint64_t t;
	uint8_t from, len, injected;
	uint8_t data[32];
} nrf_air_log_t;

#define NRF_AIR_LOG 4096
#define NRF_ONAIR 32

typedef struct nrf_air {
	nrf_chip_t chip[NRF_MAX_CHIPS];
	int nchips;
	double loss;                 /* probability that a packet (or ack) is lost */
	uint64_t delay;              /* relay delay in cycles, 0 = direct */
	uint64_t rng;
	uint64_t freq;
	struct { uint64_t t0, t1; uint8_t ch; int from; } onair[NRF_ONAIR];
	int onair_i;
	nrf_air_log_t log[NRF_AIR_LOG];
	uint32_t log_w, log_r, log_lost;
} nrf_air_t;

void nrf_air_init(nrf_air_t *air, uint64_t seed);
/* attach a chip to an AVR: SPI port '0', the pins given as port letter and bit */
nrf_chip_t *nrf_attach(nrf_air_t *air, avr_t *avr, const char *name,
                       char csn_port, int csn_bit, char ce_port, int ce_bit,
                       char irq_port, int irq_bit);
/* after a reset of the chip's AVR (which drops its cycle timers) */
void nrf_rearm(nrf_chip_t *c);
/* put a payload on the air as an attacker would: addressed to what `to` listens on
   pipe 0 or 1 (the first enabled), no ack requested */
int nrf_inject(nrf_air_t *air, int to, const uint8_t *data, int len);

#endif
