/* dwt_clock.c - see dwt_clock.h. */
#include "dwt_clock.h"

#define REG(addr) (*(volatile uint32_t *)(addr))
#define DEMCR REG(0xE000EDFCu)
#define DWT_CTRL REG(0xE0001000u)
#define DWT_CYCCNT REG(0xE0001004u)

static uint32_t g_last_cycles;
static uint32_t g_cycle_rest;
static uint32_t g_time_us;

void dwt_clock_start(void)
{
    DEMCR |= 1u << 24;  /* TRCENA */
    DWT_CYCCNT = 0u;
    DWT_CTRL |= 1u;     /* CYCCNTENA */
    g_last_cycles = 0u;
    g_cycle_rest = 0u;
    g_time_us = 0u;
}

uint32_t dwt_clock_us(uint32_t cycles_per_us)
{
    uint32_t now = DWT_CYCCNT;

    g_cycle_rest += now - g_last_cycles;
    g_last_cycles = now;
    g_time_us += g_cycle_rest / cycles_per_us;
    g_cycle_rest %= cycles_per_us;
    return g_time_us;
}
