/*
 * pil_trace.c - unicorn block hook of the PIL tier (sim/sil/pil.py), in C so that the emulated
 * firmware runs without a Python call per translated block.
 *
 * For every executed block it adds the block's instruction count and cycle estimate from
 * per-halfword prefix-sum tables that pil.py derives from export.measure.target.cycle_estimate, plus the
 * extra cycles of a taken branch when the previous block did not fall through into this one.
 * It stops the emulation when the slice exceeds its block limit (a firmware that never returns
 * to its poll loop) or when a block lies outside the tables (code run from outside the image).
 */
#include <stdint.h>

typedef int (*pil_stop_fn)(void *uc);

typedef struct {
    uint32_t base;            /* address of halfword 0 of the tables */
    uint32_t n_half;          /* the tables have n_half + 1 entries */
    const int64_t *cum_n;     /* instruction starts before each halfword */
    const int64_t *cum_lo;    /* cycles (low estimate) of the instructions before it */
    const int64_t *cum_hi;
    const int64_t *pen_lo;    /* extra cycles when the instruction ending here branches */
    const int64_t *pen_hi;
    uint64_t insns;           /* executed instructions since reset (the core clock) */
    uint64_t s_blocks;        /* this slice: blocks, instructions, cycle estimate */
    uint64_t s_insns;
    uint64_t s_lo;
    uint64_t s_hi;
    uint64_t block_limit;
    uint32_t prev_end;        /* where the previous block ended, 0 before the first */
    uint32_t outside;         /* a block address outside the tables, 0 when none */
    pil_stop_fn stop;         /* uc_emu_stop */
} pil_trace_t;

void pil_block_hook(void *uc, uint64_t address, uint32_t size, void *user_data);

void pil_block_hook(void *uc, uint64_t address, uint32_t size, void *user_data)
{
    pil_trace_t *t = (pil_trace_t *)user_data;
    uint64_t i;
    uint64_t j;
    uint64_t n;

    if (t->prev_end != 0u && (uint32_t)address != t->prev_end) {
        i = (uint64_t)(t->prev_end - t->base) / 2u;
        t->s_lo += (uint64_t)t->pen_lo[i];
        t->s_hi += (uint64_t)t->pen_hi[i];
    }
    if (address < t->base || (address + size - t->base) / 2u > t->n_half) {
        t->outside = (uint32_t)address;
        t->prev_end = 0u;
        (void)t->stop(uc);
        return;
    }
    i = (address - t->base) / 2u;
    j = (address + size - t->base) / 2u;
    n = (uint64_t)(t->cum_n[j] - t->cum_n[i]);
    t->insns += n;
    t->s_insns += n;
    t->s_lo += (uint64_t)(t->cum_lo[j] - t->cum_lo[i]);
    t->s_hi += (uint64_t)(t->cum_hi[j] - t->cum_hi[i]);
    t->prev_end = (uint32_t)(address + size);
    t->s_blocks++;
    if (t->s_blocks >= t->block_limit) {
        (void)t->stop(uc);
    }
}
