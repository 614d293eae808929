#ifndef RIG_APP_H
#define RIG_APP_H

#include <stdint.h>

#define RIG_RATE_MIN_HZ 50
#define RIG_RATE_MAX_HZ 20000
#define RIG_QUEUE_FRAMES 64 /* frames sampled but not yet written: 64 ms at 1 kHz */

void app_init(void);
void app_poll(void); /* the main loop's body: commands in, queued frames out */
void app_tick(void); /* the sample timer's interrupt: one frame into the queue */
uint32_t app_dropped(void); /* frames dropped because the link did not take them (a sequence gap) */

#endif
