/* The host build's stand-in for the board: the link is stdin/stdout, the timer is the main loop
 * calling the tick for every period that has passed on CLOCK_MONOTONIC (the board's timer, paced in
 * real time), and the ADC is synthetic: channel c of the k-th reading is k * (c + 1) - 1000 c, which
 * a test can check frame by frame. Same application and protocol source as the board. */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <time.h>
#include <unistd.h>

#include "../src/app.h"
#include "../src/board.h"

static uint64_t t0_us;
static uint32_t period_us;
static uint64_t next_tick_us;
static void (*tick)(void);
static uint32_t readings;
static int stdin_open = 1;

static uint64_t now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

void hal_init(void) {
    t0_us = now_us();
    fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
}

uint64_t hal_micros(void) { return next_tick_us ? next_tick_us - t0_us : now_us() - t0_us; }

void hal_adc_read(int32_t counts[RIG_CHANNELS]) {
    for (int c = 0; c < RIG_CHANNELS; c++) counts[c] = (int32_t)(readings * (uint32_t)(c + 1)) - 1000 * c;
    readings++;
}

void hal_serial_write(const uint8_t *data, size_t n) {
    while (n) {
        ssize_t w = write(STDOUT_FILENO, data, n);
        if (w < 0) {
            if (errno == EINTR) continue;
            stdin_open = 0; /* the host went away */
            return;
        }
        data += w;
        n -= (size_t)w;
    }
}

size_t hal_serial_read(uint8_t *data, size_t max) {
    ssize_t r = read(STDIN_FILENO, data, max);
    if (r == 0) stdin_open = 0;
    return r > 0 ? (size_t)r : 0;
}

void hal_timer(uint32_t period, void (*on_tick)(void)) {
    period_us = period;
    tick = on_tick;
    next_tick_us = 0;
    if (period) next_tick_us = now_us() + period;
}

int hal_running(void) { return stdin_open; }

/* the timer's interrupts that are due: each tick sees hal_micros() at its own scheduled time */
static void service_timer(void) {
    if (!period_us || !tick) return;
    uint64_t now = now_us();
    while (period_us && next_tick_us <= now) {
        tick();
        next_tick_us += period_us;
    }
}

int main(void) {
    hal_init();
    app_init();
    while (hal_running()) {
        service_timer();
        app_poll();
        struct timespec pause = {0, 100000}; /* 0.1 ms: the loop of a board waiting for its timer */
        nanosleep(&pause, NULL);
    }
    fprintf(stderr, "board-host: host closed the link; %u frames dropped\n", (unsigned)app_dropped());
    return 0;
}
