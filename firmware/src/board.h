/* What the application needs of the hardware: one function each, implemented by rp2040/hal_rp2040.c
 * on the board and by host/hal_host.c in the host build (stdin/stdout, a synthetic ADC). */
#ifndef RIG_BOARD_H
#define RIG_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "protocol.h"

void hal_init(void);
/* sample every channel now (raw counts, the scale and offset are the host's configuration) */
void hal_adc_read(int32_t counts[RIG_CHANNELS]);
/* the link to the host: write all of it (blocking), read what has arrived (non-blocking) */
void hal_serial_write(const uint8_t *data, size_t n);
size_t hal_serial_read(uint8_t *data, size_t max);
/* microseconds since hal_init */
uint64_t hal_micros(void);
/* a periodic hardware timer calling on_tick from its interrupt; period in microseconds, 0 stops it */
void hal_timer(uint32_t period_us, void (*on_tick)(void));
/* 1 while the host link is open (on the host build: until stdin closes) */
int hal_running(void);

#endif
