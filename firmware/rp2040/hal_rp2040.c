/* The board: a Raspberry Pi Pico (RP2040) with an MCP3208 (8 channels, 12 bits) on SPI0, the host
 * link on USB CDC through the SDK's stdio_usb (it brings TinyUSB's configuration and descriptors),
 * the sample timer a repeating hardware alarm. Built with the Pico SDK (firmware/rp2040/CMakeLists.txt);
 * not built in CI, which builds the same application and protocol source against host/hal_host.c.
 * Wiring and flashing: docs/hardware.md (everything at 3.3 V: the RP2040's pins are not 5 V tolerant).
 *
 * Channels 0-5 of the MCP3208 are a_body, a_wheel, defl_susp, defl_tyre, x_input, spare; the counts
 * are sent as they are (0..4095), the host's daq.serial.scale / offset make them SI. */
#include <stdio.h>

#include "hardware/spi.h"
#include "pico/stdio_usb.h"
#include "pico/stdlib.h"

#include "../src/app.h"
#include "../src/board.h"

#define PIN_MISO 16
#define PIN_CS 17
#define PIN_SCK 18
#define PIN_MOSI 19
#define SPI_HZ 1000000 /* the MCP3208 at 3.3 V: 1 MHz; six channels take about 150 us of each tick */

static repeating_timer_t timer;
static int timer_running;
static void (*tick)(void);

void hal_init(void) {
    stdio_usb_init();
    stdio_set_translate_crlf(&stdio_usb, false); /* binary frames: no \n -> \r\n */
    spi_init(spi0, SPI_HZ);
    gpio_set_function(PIN_MISO, GPIO_FUNC_SPI);
    gpio_set_function(PIN_SCK, GPIO_FUNC_SPI);
    gpio_set_function(PIN_MOSI, GPIO_FUNC_SPI);
    gpio_init(PIN_CS);
    gpio_set_dir(PIN_CS, GPIO_OUT);
    gpio_put(PIN_CS, 1);
}

static int32_t mcp3208(int channel) {
    /* start bit, single-ended, channel in D2..D0: the 12-bit answer straddles the last two bytes */
    uint8_t tx[3] = {(uint8_t)(0x06 | ((channel & 4) >> 2)), (uint8_t)((channel & 3) << 6), 0};
    uint8_t rx[3];
    gpio_put(PIN_CS, 0);
    spi_write_read_blocking(spi0, tx, rx, 3);
    gpio_put(PIN_CS, 1);
    return ((rx[1] & 0x0F) << 8) | rx[2];
}

void hal_adc_read(int32_t counts[RIG_CHANNELS]) {
    for (int c = 0; c < RIG_CHANNELS; c++) counts[c] = mcp3208(c);
}

void hal_serial_write(const uint8_t *data, size_t n) {
    if (!stdio_usb_connected()) return; /* no host: the frames go nowhere (the host counts the gap) */
    fwrite(data, 1, n, stdout);
    fflush(stdout);
}

size_t hal_serial_read(uint8_t *data, size_t max) {
    size_t n = 0;
    int c;
    while (n < max && (c = getchar_timeout_us(0)) != PICO_ERROR_TIMEOUT) data[n++] = (uint8_t)c;
    return n;
}

uint64_t hal_micros(void) { return time_us_64(); }

static bool on_alarm(repeating_timer_t *t) {
    (void)t;
    if (tick) tick();
    return true;
}

void hal_timer(uint32_t period_us, void (*on_tick)(void)) {
    if (timer_running) {
        cancel_repeating_timer(&timer);
        timer_running = 0;
    }
    tick = on_tick;
    if (period_us) /* negative: the period runs from one alarm to the next, not from the callback's end */
        timer_running = add_repeating_timer_us(-(int64_t)period_us, on_alarm, NULL, &timer);
}

int hal_running(void) { return 1; }

int main(void) {
    hal_init();
    app_init();
    for (;;) app_poll();
}
