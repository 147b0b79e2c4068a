/* mehas_host.c - see mehas_host.h. */
#define _GNU_SOURCE

#include "mehas_host.h"

#include <errno.h>
#include <sched.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

uint64_t mehas_mono_us(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

double mehas_realtime_s(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

void mehas_sleep_until_us(uint64_t t_us, const volatile sig_atomic_t *stop)
{
    struct timespec ts;
    ts.tv_sec = (time_t)(t_us / 1000000u);
    ts.tv_nsec = (long)((t_us % 1000000u) * 1000u);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR && (stop == NULL || !*stop)) {
    }
}

void mehas_sched_fifo(const char *prog, int prio)
{
    struct sched_param sp;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = prio;
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0)
        fprintf(stderr, "%s: SCHED_FIFO priority %d not permitted (%s): needs root or CAP_SYS_NICE; continuing with the default scheduler\n",
                prog, prio, strerror(errno));
}

void mehas_lock_memory(const char *prog)
{
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
        fprintf(stderr, "%s: mlockall not permitted (%s): needs CAP_IPC_LOCK or a higher RLIMIT_MEMLOCK; continuing unlocked\n",
                prog, strerror(errno));
}
