/* NRF24L01(+) model: see nrf24.h. Datasheet references: nRF24L01+ Product Specification 1.0,
 * sections 6.1 (modes), 7 (Enhanced ShockBurst), 8 (SPI commands), 9 (register map). */
#include <stdio.h>
#include <string.h>

#include <avr_ioport.h>
#include <avr_spi.h>
#include <sim_cycle_timers.h>
#include <sim_interrupts.h>
#include <sim_io.h>
#include <sim_regbit.h>

#include "nrf24.h"

enum { CONFIG = 0x00, EN_AA, EN_RXADDR, SETUP_AW, SETUP_RETR, RF_CH, RF_SETUP, STATUS,
       OBSERVE_TX, RPD, RX_ADDR_P0, RX_ADDR_P1, RX_ADDR_P2, RX_ADDR_P3, RX_ADDR_P4,
       RX_ADDR_P5, TX_ADDR, RX_PW_P0, FIFO_STATUS = 0x17, DYNPD = 0x1C, FEATURE = 0x1D };
enum { RX_DR = 0x40, TX_DS = 0x20, MAX_RT = 0x10 };
enum { PRIM_RX = 0x01, PWR_UP = 0x02, CRCO = 0x04, EN_CRC = 0x08 };
enum { EV_TX_START = 1, EV_TX_END, EV_ACK, EV_ACK_TIMEOUT, EV_DELIVER };

typedef struct spi_hook spi_hook_t;
struct spi_hook {
	avr_spi_t *spi;
	nrf_chip_t *chip;
	uint8_t mosi;
};
static spi_hook_t hooks[NRF_MAX_CHIPS];
static void spdr_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param);

/* ---- small helpers ------------------------------------------------------------------ */

static uint64_t us(nrf_air_t *air, double microseconds)
{
	return (uint64_t)(microseconds * (double)air->freq / 1e6 + 0.5);
}

static double rnd(nrf_air_t *air)      /* splitmix64 -> [0, 1) */
{
	uint64_t z = (air->rng += 0x9E3779B97F4A7C15ull);
	z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
	z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
	z ^= z >> 31;
	return (double)(z >> 11) / 9007199254740992.0;
}

static int aw_bytes(nrf_chip_t *c)
{
	int aw = c->reg[SETUP_AW] & 3;
	return aw ? aw + 2 : 5;        /* 00 is illegal; the chip then behaves as 5 bytes */
}

static int crc_bytes(nrf_chip_t *c)
{
	if (!(c->reg[CONFIG] & EN_CRC) && !(c->reg[EN_AA] & 0x3F))
		return 0;
	return (c->reg[CONFIG] & CRCO) ? 2 : 1;   /* auto-ack forces CRC on */
}

static int rate_code(nrf_chip_t *c)       /* 0 = 1 Mbps, 1 = 2 Mbps, 2 = 250 kbps */
{
	if (c->reg[RF_SETUP] & 0x20)
		return 2;
	return (c->reg[RF_SETUP] & 0x08) ? 1 : 0;
}

static double bit_us(int rate)
{
	return rate == 1 ? 0.5 : rate == 2 ? 4.0 : 1.0;
}

static uint64_t airtime(nrf_air_t *air, int rate, int aw, int len, int crc)
{
	/* preamble 1 B, address, 9-bit packet control field, payload, CRC */
	return us(air, bit_us(rate) * (8.0 * (1 + aw + len + crc) + 9.0));
}

static int dpl_on(nrf_chip_t *c, int pipe)
{
	return (c->reg[FEATURE] & 0x04) && (c->reg[DYNPD] & (1 << pipe));
}

static void update_irq(nrf_chip_t *c)
{
	uint8_t pending = c->reg[STATUS] & 0x70 & ~(c->reg[CONFIG] & 0x70);
	if (c->irq_pin)
		avr_raise_irq(c->irq_pin, pending ? 0 : 1);
}

static uint8_t status(nrf_chip_t *c)
{
	uint8_t s = c->reg[STATUS] & 0x70;
	s |= (c->rx_n ? (c->rx_pipe[0] & 7) : 7) << 1;
	if (c->tx_n == NRF_FIFO)
		s |= 1;
	return s;
}

static uint8_t fifo_status(nrf_chip_t *c)
{
	uint8_t s = 0;
	if (c->tx_n == NRF_FIFO) s |= 0x20;
	if (c->tx_n == 0) s |= 0x10;
	if (c->rx_n == NRF_FIFO) s |= 0x02;
	if (c->rx_n == 0) s |= 0x01;
	return s;
}

/* ---- per-chip event queue, driven by a cycle timer of the chip's own AVR ---------------- */

static void process(nrf_chip_t *c, nrf_event_t *e);

static avr_cycle_count_t chip_timer(avr_t *avr, avr_cycle_count_t when, void *param)
{
	nrf_chip_t *c = param;
	c->in_timer = 1;
	for (;;) {
		int best = -1;
		for (int i = 0; i < c->nev; i++)
			if (c->ev[i].when <= avr->cycle && (best < 0 || c->ev[i].when < c->ev[best].when))
				best = i;
		if (best < 0)
			break;
		nrf_event_t e = c->ev[best];
		c->ev[best] = c->ev[--c->nev];
		process(c, &e);
	}
	c->in_timer = 0;
	uint64_t next = UINT64_MAX;
	for (int i = 0; i < c->nev; i++)
		if (c->ev[i].when < next)
			next = c->ev[i].when;
	return next == UINT64_MAX ? 0 : (next > avr->cycle ? next : avr->cycle + 1);
}

static void schedule(nrf_chip_t *c, uint64_t when, int kind, uint32_t tag, const nrf_packet_t *p)
{
	if (c->nev == NRF_EVQ) {
		fprintf(stderr, "[nrf24 %s] event queue full, event dropped\n", c->name);
		return;
	}
	nrf_event_t *e = &c->ev[c->nev++];
	e->when = when;
	e->kind = kind;
	e->tag = tag;
	if (p)
		e->pkt = *p;
	if (c->in_timer)
		return;                  /* chip_timer re-arms itself when it returns */
	uint64_t next = UINT64_MAX;
	for (int i = 0; i < c->nev; i++)
		if (c->ev[i].when < next)
			next = c->ev[i].when;
	avr_cycle_count_t in = next > c->avr->cycle ? next - c->avr->cycle : 0;
	avr_cycle_timer_register(c->avr, in, chip_timer, c);
}

static void cancel(nrf_chip_t *c, int kind)
{
	for (int i = 0; i < c->nev;)
		if (c->ev[i].kind == kind)
			c->ev[i] = c->ev[--c->nev];
		else
			i++;
}

/* ---- the radio state machine -------------------------------------------------------- */

static void maybe_start_tx(nrf_chip_t *c)
{
	uint64_t now = c->avr->cycle;
	if (c->tx_busy || c->tx_pending_start)
		return;
	if (!(c->reg[CONFIG] & PWR_UP) || (c->reg[CONFIG] & PRIM_RX) || !c->ce)
		return;
	if (!c->tx_n || (c->reg[STATUS] & MAX_RT))
		return;
	uint64_t t = (now > c->pwr_ready ? now : c->pwr_ready) + us(c->air, 130);
	c->tx_pending_start = 1;
	c->tx_tries = 0;
	if (!c->head_tried)
		c->pid = (c->pid + 1) & 3;  /* a new payload gets a new packet id */
	schedule(c, t, EV_TX_START, 0, NULL);
}

static void mode_changed(nrf_chip_t *c, uint8_t old_config, int old_ce)
{
	uint64_t now = c->avr->cycle;
	uint8_t cfg = c->reg[CONFIG];
	if ((cfg & PWR_UP) && !(old_config & PWR_UP))
		c->pwr_ready = now + us(c->air, 1500);         /* Tpd2stby, worst case */
	if (!(cfg & PWR_UP)) {                             /* power down aborts everything */
		cancel(c, EV_TX_START);
		cancel(c, EV_TX_END);
		cancel(c, EV_ACK);
		cancel(c, EV_ACK_TIMEOUT);
		c->tx_busy = c->tx_pending_start = 0;
	}
	int rx = (cfg & PWR_UP) && (cfg & PRIM_RX) && c->ce;
	int was_rx = (old_config & PWR_UP) && (old_config & PRIM_RX) && old_ce;
	if (rx && !was_rx) {
		uint64_t base = now > c->pwr_ready ? now : c->pwr_ready;
		c->rx_ready = base + us(c->air, 130);
	}
	maybe_start_tx(c);
}

static void onair_add(nrf_air_t *air, uint64_t t0, uint64_t t1, uint8_t ch, int from)
{
	air->onair[air->onair_i].t0 = t0;
	air->onair[air->onair_i].t1 = t1;
	air->onair[air->onair_i].ch = ch;
	air->onair[air->onair_i].from = from;
	air->onair_i = (air->onair_i + 1) % NRF_ONAIR;
}

static int collided(nrf_air_t *air, const nrf_packet_t *p)
{
	for (int i = 0; i < NRF_ONAIR; i++) {
		if (air->onair[i].t1 == 0 || air->onair[i].ch != p->ch)
			continue;
		if (air->onair[i].t0 == p->t_start && air->onair[i].t1 == p->t_end)
			continue;                                   /* itself */
		if (air->onair[i].t0 < p->t_end && p->t_start < air->onair[i].t1)
			return 1;
	}
	return 0;
}

static void air_log(nrf_air_t *air, const nrf_packet_t *p)
{
	if (air->log_w - air->log_r == NRF_AIR_LOG) {
		air->log_r++;
		air->log_lost++;
	}
	nrf_air_log_t *l = &air->log[air->log_w++ % NRF_AIR_LOG];
	l->t = p->t_start;
	l->from = p->from;
	l->len = p->len;
	l->injected = p->injected;
	memcpy(l->data, p->data, p->len);
}

static void tx_start(nrf_chip_t *c)
{
	nrf_air_t *air = c->air;
	c->tx_pending_start = 0;
	if (!c->tx_n || !(c->reg[CONFIG] & PWR_UP))
		return;
	c->tx_busy = 1;
	c->head_tried = 1;
	c->attempt++;
	nrf_packet_t p;
	memset(&p, 0, sizeof p);
	p.aw = aw_bytes(c);
	memcpy(p.addr, c->tx_addr, 5);
	p.ch = c->reg[RF_CH] & 0x7F;
	p.rate = rate_code(c);
	p.crc = crc_bytes(c);
	p.dpl = dpl_on(c, 0);
	p.len = c->tx_len[0];
	memcpy(p.data, c->tx_fifo[0], p.len);
	p.pid = c->pid;
	p.no_ack = c->tx_noack[0] || !(c->reg[EN_AA] & 1);
	p.from = c->index;
	p.t_start = c->avr->cycle;
	p.t_end = p.t_start + airtime(air, p.rate, p.aw, p.len, p.crc);
	p.attempt = c->attempt;
	onair_add(air, p.t_start, p.t_end, p.ch, c->index);
	c->st.tx_packets++;
	if (c->tx_tries)
		c->st.tx_retransmits++;
	schedule(c, p.t_end, EV_TX_END, c->attempt, &p);
}

static void tx_done(nrf_chip_t *c)
{
	/* payload leaves the FIFO (unless FLUSH_TX emptied it meanwhile) */
	for (int i = 1; i < c->tx_n; i++) {
		memcpy(c->tx_fifo[i - 1], c->tx_fifo[i], 32);
		c->tx_len[i - 1] = c->tx_len[i];
		c->tx_noack[i - 1] = c->tx_noack[i];
	}
	if (c->tx_n)
		c->tx_n--;
	c->tx_busy = 0;
	c->head_tried = 0;
	c->reg[OBSERVE_TX] = (c->reg[OBSERVE_TX] & 0xF0) | (c->tx_tries & 0x0F);
	c->reg[STATUS] |= TX_DS;
	update_irq(c);
	maybe_start_tx(c);       /* CE still high: next payload (standby-II -> TX) */
	if (!c->tx_busy && !c->tx_pending_start && (c->reg[CONFIG] & PRIM_RX) && c->ce)
		c->rx_ready = c->avr->cycle + us(c->air, 130);
}

static int pipe_for(nrf_chip_t *r, const nrf_packet_t *p)
{
	if (aw_bytes(r) != p->aw)
		return -1;
	for (int pipe = 0; pipe < 6; pipe++) {
		if (!(r->reg[EN_RXADDR] & (1 << pipe)))
			continue;
		uint8_t a[5];
		if (pipe == 0)
			memcpy(a, r->rx_addr_p0, 5);
		else {
			memcpy(a, r->rx_addr_p1, 5);
			if (pipe > 1)
				a[0] = r->reg[RX_ADDR_P0 + pipe];
		}
		if (!memcmp(a, p->addr, p->aw))
			return pipe;
	}
	return -1;
}

static void deliver(nrf_chip_t *r, const nrf_packet_t *p, int relayed)
{
	nrf_air_t *air = r->air;
	nrf_chip_t *s = &air->chip[p->from];
	uint64_t now = r->avr->cycle;
	int listening = (r->reg[CONFIG] & PWR_UP) && (r->reg[CONFIG] & PRIM_RX) && r->ce &&
	                !r->tx_busy && !r->tx_pending_start && r->rx_ready <= p->t_start + us(air, 1);
	if (relayed)     /* the relay re-sends on the receiver's terms: only needs it listening now */
		listening = (r->reg[CONFIG] & PWR_UP) && (r->reg[CONFIG] & PRIM_RX) && r->ce &&
		            !r->tx_busy && !r->tx_pending_start && r->rx_ready <= now;
	if (!listening) {
		r->st.rx_not_listening++;
		return;
	}
	if ((r->reg[RF_CH] & 0x7F) != p->ch || rate_code(r) != p->rate || crc_bytes(r) != p->crc) {
		r->st.rx_mismatch++;
		return;
	}
	int pipe = pipe_for(r, p);
	if (pipe < 0) {
		r->st.rx_mismatch++;
		return;
	}
	if (dpl_on(r, pipe) != p->dpl || (!p->dpl && (r->reg[RX_PW_P0 + pipe] & 0x3F) != p->len)) {
		r->st.rx_mismatch++;          /* the packet control field / CRC do not match */
		return;
	}
	if (!relayed && collided(air, p)) {
		r->st.collisions++;
		return;
	}
	if (r->rx_n == NRF_FIFO) {
		r->st.rx_fifo_full++;          /* discarded and not acked: the sender retries */
		return;
	}
	int want_ack = !p->no_ack && (r->reg[EN_AA] & (1 << pipe));
	int dup = r->last_valid[pipe] && r->last_pid[pipe] == p->pid && r->last_len[pipe] == p->len &&
	          !memcmp(r->last_data[pipe], p->data, p->len) && !p->injected;
	if (dup)
		r->st.rx_duplicates++;
	else {
		memcpy(r->rx_fifo[r->rx_n], p->data, p->len);
		r->rx_len[r->rx_n] = p->len;
		r->rx_pipe[r->rx_n] = pipe;
		r->rx_n++;
		r->st.rx_stored++;
		r->reg[STATUS] |= RX_DR;
		update_irq(r);
		r->last_valid[pipe] = 1;
		r->last_pid[pipe] = p->pid;
		r->last_len[pipe] = p->len;
		memcpy(r->last_data[pipe], p->data, p->len);
	}
	if (want_ack && !relayed && !p->injected) {
		/* the ack: receiver turns round (130 us) and sends an empty packet to the sender's
		   pipe 0, which must hold the TX address */
		uint64_t t0 = p->t_end + us(air, 130);
		uint64_t t1 = t0 + airtime(air, p->rate, p->aw, 0, p->crc);
		onair_add(air, t0, t1, p->ch, r->index);
		int heard = (s->reg[EN_RXADDR] & 1) && !memcmp(s->rx_addr_p0, p->addr, p->aw);
		if (heard && rnd(air) >= air->loss)
			schedule(s, t1, EV_ACK, p->attempt, NULL);
		else if (heard)
			s->st.lost_air++;
	}
}

static void process(nrf_chip_t *c, nrf_event_t *e)
{
	nrf_air_t *air = c->air;
	switch (e->kind) {
	case EV_TX_START:
		tx_start(c);
		break;
	case EV_TX_END: {
		nrf_packet_t *p = &e->pkt;
		air_log(air, p);
		for (int i = 0; i < air->nchips; i++) {
			if (i == c->index)
				continue;
			nrf_chip_t *r = &air->chip[i];
			if (rnd(air) < air->loss) {
				r->st.lost_air++;
				continue;
			}
			if (air->delay)
				schedule(r, p->t_end + air->delay, EV_DELIVER, 1, p);
			else
				schedule(r, p->t_end, EV_DELIVER, 0, p);
		}
		if (p->no_ack) {
			c->st.tx_no_ack++;
			tx_done(c);
		} else if (air->delay) {
			/* the relay acks the sender itself, at once */
			uint64_t t1 = p->t_end + us(air, 130) + airtime(air, p->rate, p->aw, 0, p->crc);
			if (rnd(air) >= air->loss)
				schedule(c, t1, EV_ACK, e->tag, NULL);
			schedule(c, p->t_end + us(air, 250.0 * ((c->reg[SETUP_RETR] >> 4) + 1)),
			         EV_ACK_TIMEOUT, e->tag, NULL);
		} else
			schedule(c, p->t_end + us(air, 250.0 * ((c->reg[SETUP_RETR] >> 4) + 1)),
			         EV_ACK_TIMEOUT, e->tag, NULL);
		break;
	}
	case EV_DELIVER:
		deliver(c, &e->pkt, e->tag);
		break;
	case EV_ACK:
		if (c->tx_busy && e->tag == c->attempt) {
			cancel(c, EV_ACK_TIMEOUT);
			c->st.tx_acked++;
			tx_done(c);
		}
		break;
	case EV_ACK_TIMEOUT:
		if (!c->tx_busy || e->tag != c->attempt)
			break;
		if (c->tx_tries < (c->reg[SETUP_RETR] & 0x0F)) {
			c->tx_tries++;
			c->tx_busy = 0;
			tx_start(c);                      /* ARD already includes the turn-round */
		} else {
			c->tx_busy = 0;
			c->st.tx_max_rt++;
			uint8_t plos = c->reg[OBSERVE_TX] >> 4;
			if (plos < 15)
				plos++;
			c->reg[OBSERVE_TX] = (uint8_t)((plos << 4) | (c->tx_tries & 0x0F));
			c->reg[STATUS] |= MAX_RT;         /* payload stays in the TX FIFO */
			update_irq(c);
			if ((c->reg[CONFIG] & PRIM_RX) && c->ce)
				c->rx_ready = c->avr->cycle + us(air, 130);
		}
		break;
	}
}

void nrf_rearm(nrf_chip_t *c)
{
	/* the AVR was reset: its cycle timers are gone, the chip's pending events are not */
	uint64_t next = UINT64_MAX;
	for (int i = 0; i < c->nev; i++)
		if (c->ev[i].when < next)
			next = c->ev[i].when;
	if (next != UINT64_MAX)
		avr_cycle_timer_register(c->avr, next > c->avr->cycle ? next - c->avr->cycle : 0,
		                         chip_timer, c);
	for (int i = 0; i < NRF_MAX_CHIPS; i++)
		if (hooks[i].chip == c)
			c->avr->io[AVR_DATA_TO_IO(hooks[i].spi->r_spdr)].w.c = spdr_write;
}

int nrf_inject(nrf_air_t *air, int to, const uint8_t *data, int len)
{
	if (to < 0 || to >= air->nchips || len < 0 || len > 32)
		return -1;
	nrf_chip_t *r = &air->chip[to];
	nrf_packet_t p;
	memset(&p, 0, sizeof p);
	p.aw = aw_bytes(r);
	int pipe = (r->reg[EN_RXADDR] & 2) ? 1 : 0;
	memcpy(p.addr, pipe ? r->rx_addr_p1 : r->rx_addr_p0, 5);
	p.ch = r->reg[RF_CH] & 0x7F;
	p.rate = rate_code(r);
	p.crc = crc_bytes(r);
	p.dpl = dpl_on(r, pipe);
	p.len = (uint8_t)len;
	memcpy(p.data, data, len);
	p.pid = (uint8_t)(rnd(air) * 4);
	p.no_ack = 1;
	p.from = (uint8_t)(to == 0 && air->nchips > 1 ? 1 : 0);
	p.injected = 1;
	p.t_start = r->avr->cycle + us(air, 20);
	p.t_end = p.t_start + airtime(air, p.rate, p.aw, p.len, p.crc);
	nrf_air_log_t *l = &air->log[air->log_w++ % NRF_AIR_LOG];
	l->t = p.t_start;
	l->from = 0xFF;
	l->len = p.len;
	l->injected = 1;
	memcpy(l->data, p.data, p.len);
	schedule(r, p.t_end, EV_DELIVER, 0, &p);
	return 0;
}

/* ---- SPI commands ------------------------------------------------------------------- */

static uint8_t *addr_reg(nrf_chip_t *c, int reg)
{
	return reg == RX_ADDR_P0 ? c->rx_addr_p0 : reg == RX_ADDR_P1 ? c->rx_addr_p1
	       : reg == TX_ADDR ? c->tx_addr : NULL;
}

static void write_reg(nrf_chip_t *c, int reg, int index, uint8_t v)
{
	uint8_t *a = addr_reg(c, reg);
	if (a) {
		if (index < 5)
			a[index] = v;
		return;
	}
	if (index)
		return;
	uint8_t old = c->reg[CONFIG];
	switch (reg) {
	case STATUS:
		c->reg[STATUS] &= ~(v & 0x70);     /* write 1 to clear */
		update_irq(c);
		if (!(c->reg[STATUS] & MAX_RT))
			maybe_start_tx(c);
		return;
	case OBSERVE_TX: case RPD: case FIFO_STATUS:
		return;                            /* read-only */
	case RF_CH:
		c->reg[OBSERVE_TX] &= 0x0F;        /* writing RF_CH resets PLOS_CNT */
		c->reg[RF_CH] = v & 0x7F;
		return;
	case CONFIG:
		c->reg[CONFIG] = v & 0x7F;
		update_irq(c);
		mode_changed(c, old, c->ce);
		return;
	default:
		if (reg < 0x18 || reg == DYNPD || reg == FEATURE)
			c->reg[reg] = v;
	}
}

static uint8_t read_reg(nrf_chip_t *c, int reg, int index)
{
	uint8_t *a = addr_reg(c, reg);
	if (a)
		return index < aw_bytes(c) ? a[index] : 0;
	if (reg == STATUS)
		return status(c);
	if (reg == FIFO_STATUS)
		return fifo_status(c);
	return c->reg[reg & 0x1F];
}

/* one byte exchanged with CSN low: returns the byte the chip shifts out */
static uint8_t spi_byte(nrf_chip_t *c, uint8_t mosi)
{
	c->st.spi_bytes++;
	if (!c->in_cmd) {
		c->in_cmd = 1;
		c->cmd = mosi;
		c->nbytes = 0;
		uint8_t st = status(c);
		switch (mosi) {
		case 0xE1: c->tx_n = 0; c->head_tried = 0; break;                    /* FLUSH_TX */
		case 0xE2: c->rx_n = 0; break;                      /* FLUSH_RX */
		case 0xFF: case 0x50: case 0x60: case 0x61: case 0xA0: case 0xB0: case 0xE3: break;
		default:
			if ((mosi & 0xC0) != 0x00 && (mosi & 0xF8) != 0xA8)
				c->st.bad_commands++;
		}
		return st;
	}
	int i = c->nbytes++;
	uint8_t cmd = c->cmd;
	if ((cmd & 0xE0) == 0x00)                                 /* R_REGISTER */
		return read_reg(c, cmd & 0x1F, i);
	if ((cmd & 0xE0) == 0x20) {                               /* W_REGISTER */
		write_reg(c, cmd & 0x1F, i, mosi);
		return 0;
	}
	if (cmd == 0x60)                                          /* R_RX_PL_WID */
		return c->rx_n ? c->rx_len[0] : 0;
	if (cmd == 0x61)                                          /* R_RX_PAYLOAD */
		return (c->rx_n && i < c->rx_len[0]) ? c->rx_fifo[0][i] : 0;
	if (cmd == 0xA0 || cmd == 0xB0) {                         /* W_TX_PAYLOAD (_NO_ACK) */
		if (i < 32)
			c->buf[i] = mosi;
		return 0;
	}
	return 0;
}

static void spi_end(nrf_chip_t *c)
{
	if (!c->in_cmd)
		return;
	c->in_cmd = 0;
	uint8_t cmd = c->cmd;
	if (cmd == 0x61 && c->nbytes && c->rx_n) {              /* payload read: pop it */
		for (int i = 1; i < c->rx_n; i++) {
			memcpy(c->rx_fifo[i - 1], c->rx_fifo[i], 32);
			c->rx_len[i - 1] = c->rx_len[i];
			c->rx_pipe[i - 1] = c->rx_pipe[i];
		}
		c->rx_n--;
	}
	if ((cmd == 0xA0 || cmd == 0xB0) && c->nbytes) {
		if (c->tx_n < NRF_FIFO) {
			int n = c->nbytes > 32 ? 32 : c->nbytes;
			memcpy(c->tx_fifo[c->tx_n], c->buf, n);
			c->tx_len[c->tx_n] = (uint8_t)n;
			c->tx_noack[c->tx_n] = cmd == 0xB0 && (c->reg[FEATURE] & 1);
			c->tx_n++;
			maybe_start_tx(c);
		} else
			c->st.bad_commands++;
	}
	if (cmd == 0xE3)                                        /* REUSE_TX_PL: not modelled */
		c->st.bad_commands++;
}

/* ---- wiring to the AVR ------------------------------------------------------------------ */

static avr_cycle_count_t spi_done(avr_t *avr, avr_cycle_count_t when, void *param)
{
	spi_hook_t *h = param;
	avr_spi_t *p = h->spi;
	if (!avr_regbit_get(avr, p->spe) || !avr_regbit_get(avr, p->mstr))
		return 0;
	uint8_t miso = 0xFF;
	if (!h->chip->csn)
		miso = spi_byte(h->chip, h->mosi);
	p->input_data_register = miso;
	avr_raise_interrupt(avr, &p->spi);
	return 0;
}

/* Replaces simavr 1.6's SPDR write handler, which takes 100 us per byte whatever the clock:
   a transfer takes 8 SCK periods of the divider set in SPCR/SPSR. */
static void spdr_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
	spi_hook_t *h = param;
	avr_spi_t *p = h->spi;
	avr_regbit_clear(avr, p->spi.raised);
	avr->data[addr] = v;
	h->mosi = v;
	static const int div[4] = { 4, 16, 64, 128 };
	int d = div[avr_regbit_get(avr, p->spr[0]) | (avr_regbit_get(avr, p->spr[1]) << 1)];
	if (avr_regbit_get(avr, p->spr[2]))
		d /= 2;
	avr_cycle_timer_register(avr, (avr_cycle_count_t)(8 * d), spi_done, h);
}

static void csn_hook(avr_irq_t *irq, uint32_t value, void *param)
{
	nrf_chip_t *c = param;
	int v = value & 1;
	if (v == c->csn)
		return;
	c->csn = v;
	if (v)
		spi_end(c);
	else
		c->in_cmd = 0;
}

static void ce_hook(avr_irq_t *irq, uint32_t value, void *param)
{
	nrf_chip_t *c = param;
	int v = value & 1;
	if (v == c->ce)
		return;
	int old = c->ce;
	c->ce = v;
	mode_changed(c, c->reg[CONFIG], old);
}

static void reset_chip(nrf_chip_t *c)
{
	memset(c->reg, 0, sizeof c->reg);
	c->reg[CONFIG] = 0x08;
	c->reg[EN_AA] = 0x3F;
	c->reg[EN_RXADDR] = 0x03;
	c->reg[SETUP_AW] = 0x03;
	c->reg[SETUP_RETR] = 0x03;
	c->reg[RF_CH] = 0x02;
	c->reg[RF_SETUP] = 0x0E;
	c->reg[STATUS] = 0x0E;
	c->reg[RX_ADDR_P2] = 0xC3;
	c->reg[RX_ADDR_P3] = 0xC4;
	c->reg[RX_ADDR_P4] = 0xC5;
	c->reg[RX_ADDR_P5] = 0xC6;
	memset(c->rx_addr_p0, 0xE7, 5);
	memset(c->rx_addr_p1, 0xC2, 5);
	memset(c->tx_addr, 0xE7, 5);
	c->csn = 1;
	c->ce = 0;
}

void nrf_air_init(nrf_air_t *air, uint64_t seed)
{
	memset(air, 0, sizeof *air);
	air->rng = seed;
	air->freq = 16000000;
}

static avr_irq_t *pin(avr_t *avr, char port, int bit)
{
	return avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit);
}

nrf_chip_t *nrf_attach(nrf_air_t *air, avr_t *avr, const char *name,
                       char csn_port, int csn_bit, char ce_port, int ce_bit,
                       char irq_port, int irq_bit)
{
	if (air->nchips == NRF_MAX_CHIPS)
		return NULL;
	int n = air->nchips++;
	nrf_chip_t *c = &air->chip[n];
	memset(c, 0, sizeof *c);
	c->air = air;
	c->avr = avr;
	c->index = n;
	c->name = name;
	air->freq = avr->frequency;
	reset_chip(c);
	avr_irq_register_notify(pin(avr, csn_port, csn_bit), csn_hook, c);
	avr_irq_register_notify(pin(avr, ce_port, ce_bit), ce_hook, c);
	c->irq_pin = pin(avr, irq_port, irq_bit);
	update_irq(c);

	/* find the SPI module and take over its data register */
	avr_spi_t *spi = NULL;
	for (avr_io_t *io = avr->io_port; io; io = io->next)
		if (io->kind && !strcmp(io->kind, "spi"))
			spi = (avr_spi_t *)io;
	if (!spi) {
		fprintf(stderr, "[nrf24 %s] the MCU has no SPI module\n", name);
		return NULL;
	}
	hooks[n].spi = spi;
	hooks[n].chip = c;
	avr_io_addr_t a = AVR_DATA_TO_IO(spi->r_spdr);
	avr->io[a].w.c = spdr_write;
	avr->io[a].w.param = &hooks[n];
	return c;
}
