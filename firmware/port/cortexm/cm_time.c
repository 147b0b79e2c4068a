/* cm_time.c - the monotonic microsecond clock from SysTick: a 1 ms interrupt counts
 * milliseconds (64 bits as two words), the down-counter gives the microseconds within. */
#include "cm_board.h"
#include "cm_sys.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static volatile uint32_t ms_lo, ms_hi;
static uint32_t reload, cycles_per_us;

void cm_systick_handler(void);
void cm_systick_handler(void)
{
    const uint32_t lo = ms_lo + 1u;
    if (lo == 0u) ms_hi = ms_hi + 1u;
    ms_lo = lo;
}

void cm_time_init(void)
{
    cycles_per_us = cm_board_core_hz / 1000000u;
    reload = cm_board_core_hz / 1000u - 1u;
    SYST_RVR = reload;
    SYST_CVR = 0u;
    SYST_CSR = 7u; /* enable, interrupt, processor clock */
}

uint64_t cm_time_us(void)
{
    uint32_t lo = 0u, hi = 0u, val = 0u, n;
    /* re-read when the millisecond interrupt ran in between (bounded: it runs once per ms) */
    for (n = 0; n < 8u; n++) {
        lo = ms_lo;
        hi = ms_hi;
        val = SYST_CVR;
        if (lo == ms_lo) break;
    }
    if (val > reload) val = reload;
    return (((uint64_t)hi << 32) | lo) * 1000u + (uint64_t)((reload - val) / cycles_per_us);
}
