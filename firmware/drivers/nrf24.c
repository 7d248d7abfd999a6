/* NRF24L01 driver; see nrf24.h. */
#include "nrf24.h"

#include "board.h"

/* Both ends listen and send on this pipe-0 address (random-looking: no long runs of equal
 * bits that the receiver could mistake for the preamble). */
const uint8_t NRF24_ADDRESS[5] = {0xC2, 0x8E, 0x35, 0x6B, 0xD9};

#define CONFIG_BASE (NRF_CONFIG_EN_CRC | NRF_CONFIG_CRCO | NRF_CONFIG_PWR_UP)
#define RX_CHECK_MS 10u     /* look at the FIFO this often even without an IRQ */

static uint8_t command(uint8_t c)
{
    board_nrf_csn(0);
    uint8_t status = board_spi_xfer(c);
    board_nrf_csn(1);
    return status;
}

static void write_reg(uint8_t reg, uint8_t value)
{
    board_nrf_csn(0);
    board_spi_xfer((uint8_t)(NRF_W_REGISTER | reg));
    board_spi_xfer(value);
    board_nrf_csn(1);
}

static uint8_t read_reg(uint8_t reg)
{
    board_nrf_csn(0);
    board_spi_xfer((uint8_t)(NRF_R_REGISTER | reg));
    uint8_t value = board_spi_xfer(NRF_NOP);
    board_nrf_csn(1);
    return value;
}

static void write_buf(uint8_t cmd, const uint8_t *p, uint8_t n)
{
    board_nrf_csn(0);
    board_spi_xfer(cmd);
    while (n--)
        board_spi_xfer(*p++);
    board_nrf_csn(1);
}

static void listen(void)
{
    write_reg(NRF_CONFIG, CONFIG_BASE | NRF_CONFIG_PRIM_RX);
    board_nrf_ce(1);
}

uint8_t nrf24_init(nrf24_t *r)
{
    uint8_t i;
    r->tx_len = 0;
    r->busy = 0;
    r->tries = 0;
    r->t_start = 0;
    r->pause_ms = 0;
    r->t_check = 0;
    r->rx_more = 0;
    r->stats.tx_ok = r->stats.tx_lost = r->stats.tx_retries = 0;
    r->stats.rx_ok = r->stats.rx_bad = 0;
    board_nrf_ce(0);
    board_nrf_csn(1);
    for (i = 0; i < 110; i++)               /* power-on reset of the chip: 100 ms */
        board_delay_us(1000);
    write_reg(NRF_CONFIG, NRF_CONFIG_EN_CRC | NRF_CONFIG_CRCO);     /* powered down */
    write_reg(NRF_SETUP_AW, 0x03);                                  /* 5-byte addresses */
    write_reg(NRF_SETUP_RETR, NRF24_SETUP_RETR);
    write_reg(NRF_RF_CH, NRF24_CHANNEL);
    write_reg(NRF_RF_SETUP, NRF_RF_SETUP_PWR_0DBM);
    write_reg(NRF_EN_AA, 0x01);
    write_reg(NRF_EN_RXADDR, 0x01);
    write_buf(NRF_W_REGISTER | NRF_RX_ADDR_P0, NRF24_ADDRESS, 5);
    write_buf(NRF_W_REGISTER | NRF_TX_ADDR, NRF24_ADDRESS, 5);
    write_reg(NRF_RX_PW_P0, NRF24_MAX_PAYLOAD);
    write_reg(NRF_FEATURE, NRF_FEATURE_EN_DPL);
    if (read_reg(NRF_FEATURE) != NRF_FEATURE_EN_DPL) {
        /* an original nRF24L01 (not "+") unlocks FEATURE with ACTIVATE 0x73 */
        static const uint8_t activate[1] = {0x73};
        write_buf(0x50, activate, 1);
        write_reg(NRF_FEATURE, NRF_FEATURE_EN_DPL);
    }
    write_reg(NRF_DYNPD, 0x01);
    command(NRF_FLUSH_TX);
    command(NRF_FLUSH_RX);
    write_reg(NRF_STATUS, NRF_STATUS_RX_DR | NRF_STATUS_TX_DS | NRF_STATUS_MAX_RT);
    write_reg(NRF_CONFIG, CONFIG_BASE | NRF_CONFIG_PRIM_RX);
    for (i = 0; i < 2; i++)                 /* power down -> standby: 1.5 ms */
        board_delay_us(1000);
    board_nrf_ce(1);
    r->stats.present = read_reg(NRF_RF_CH) == NRF24_CHANNEL
                       && read_reg(NRF_SETUP_RETR) == NRF24_SETUP_RETR
                       && read_reg(NRF_DYNPD) == 0x01;
    return r->stats.present;
}

uint8_t nrf24_tx_ready(const nrf24_t *r)
{
    return !r->busy && !r->tx_len;
}

static void transmit(nrf24_t *r, uint32_t now_ms)
{
    board_nrf_ce(0);
    write_reg(NRF_CONFIG, CONFIG_BASE);                 /* primary transmitter */
    command(NRF_FLUSH_TX);
    write_buf(NRF_W_TX_PAYLOAD, r->tx_buf, r->tx_len);
    board_nrf_ce(1);
    board_delay_us(15);                                 /* CE pulse >= 10 us: one payload */
    board_nrf_ce(0);
    r->busy = 1;
    r->t_start = now_ms;
}

uint8_t nrf24_send(nrf24_t *r, const uint8_t *p, uint8_t n, uint32_t now_ms)
{
    uint8_t i;
    if (!nrf24_tx_ready(r) || n == 0 || n > NRF24_MAX_PAYLOAD)
        return 0;
    for (i = 0; i < n; i++)
        r->tx_buf[i] = p[i];
    r->tx_len = n;
    r->tries = 0;
    transmit(r, now_ms);
    return 1;
}

static void finish_tx(nrf24_t *r, uint32_t now_ms)
{
    uint8_t status = command(NRF_NOP);
    if (status & NRF_STATUS_TX_DS) {
        r->stats.tx_retries += read_reg(NRF_OBSERVE_TX) & 0x0F;
        write_reg(NRF_STATUS, NRF_STATUS_TX_DS);
        r->stats.tx_ok++;
        r->tx_len = 0;
    } else if (status & NRF_STATUS_MAX_RT) {
        /* Both ends use the same ARD, so two payloads that collided would collide again at
         * every hardware retry; a random pause breaks the tie. */
        r->stats.tx_retries += read_reg(NRF_OBSERVE_TX) & 0x0F;
        write_reg(NRF_STATUS, NRF_STATUS_MAX_RT);
        command(NRF_FLUSH_TX);
        if (r->tries < NRF24_SW_RETRIES) {
            r->tries++;
            r->pause_ms = (uint16_t)(1u + (board_entropy() & 3u));
        } else {
            r->stats.tx_lost++;
            r->tx_len = 0;
        }
    } else if ((uint32_t)(now_ms - r->t_start) > NRF24_TX_TIMEOUT_MS) {
        command(NRF_FLUSH_TX);
        r->stats.tx_lost++;
        r->tx_len = 0;
    } else {
        return;                                         /* still in the air */
    }
    r->busy = 0;
    r->t_start = now_ms;
    listen();
}

static uint8_t receive(nrf24_t *r, uint8_t *out)
{
    if (read_reg(NRF_FIFO_STATUS) & NRF_FIFO_RX_EMPTY) {
        write_reg(NRF_STATUS, NRF_STATUS_RX_DR);
        r->rx_more = 0;
        return 0;
    }
    uint8_t n;
    board_nrf_csn(0);
    board_spi_xfer(NRF_R_RX_PL_WID);
    n = board_spi_xfer(NRF_NOP);
    board_nrf_csn(1);
    if (n == 0 || n > NRF24_MAX_PAYLOAD) {              /* a corrupted width: datasheet */
        command(NRF_FLUSH_RX);
        write_reg(NRF_STATUS, NRF_STATUS_RX_DR);
        r->stats.rx_bad++;
        r->rx_more = 0;
        return 0;
    }
    board_nrf_csn(0);
    board_spi_xfer(NRF_R_RX_PAYLOAD);
    for (uint8_t i = 0; i < n; i++)
        out[i] = board_spi_xfer(NRF_NOP);
    board_nrf_csn(1);
    write_reg(NRF_STATUS, NRF_STATUS_RX_DR);
    r->rx_more = !(read_reg(NRF_FIFO_STATUS) & NRF_FIFO_RX_EMPTY);
    r->stats.rx_ok++;
    return n;
}

uint8_t nrf24_poll(nrf24_t *r, uint8_t *out, uint32_t now_ms)
{
    if (r->busy) {
        finish_tx(r, now_ms);
        if (r->busy)
            return 0;
    } else if (r->tx_len && (uint32_t)(now_ms - r->t_start) >= r->pause_ms) {
        transmit(r, now_ms);
        return 0;
    }
    if (board_nrf_irq() || r->rx_more || (uint32_t)(now_ms - r->t_check) >= RX_CHECK_MS) {
        r->t_check = now_ms;
        return receive(r, out);
    }
    return 0;
}
