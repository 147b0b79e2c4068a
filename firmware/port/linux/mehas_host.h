/* mehas_host.h - host utilities of the Linux programs (node, emulator, bus tools): the clocks,
 * absolute sleeps, SCHED_FIFO and memory locking. C99 + POSIX (clock_gettime, clock_nanosleep,
 * sched_setscheduler, mlockall).
 */
#ifndef MEHAS_HOST_H
#define MEHAS_HOST_H

#include <signal.h>
#include <stdint.h>

/* CLOCK_MONOTONIC in microseconds (the clock of rx_time_us and of the real-time loops). */
uint64_t mehas_mono_us(void);

/* CLOCK_REALTIME in seconds (python-can's frame timestamps). */
double mehas_realtime_s(void);

/* Sleeps until CLOCK_MONOTONIC reaches t_us (absolute, so periods do not drift). A signal
 * interrupts the sleep only when it has set *stop (stop may be NULL: sleep through signals). */
void mehas_sleep_until_us(uint64_t t_us, const volatile sig_atomic_t *stop);

/* Asks for SCHED_FIFO at priority prio (1..99) for the calling process; when not permitted,
 * says so on stderr, prefixed with prog, and the process goes on with the default scheduler. */
void mehas_sched_fifo(const char *prog, int prio);

/* Locks the process's current and future pages in memory (mlockall); when not permitted, says
 * so on stderr, prefixed with prog, and the process goes on unlocked. */
void mehas_lock_memory(const char *prog);

#endif /* MEHAS_HOST_H */
