/*
 * hal_m4.c - the firmware HAL on an STM32F405: bxCAN1 on PB8 (RX) / PB9 (TX), 500 kbit/s from
 * the 16 MHz HSI that runs after reset, polled (no interrupts); time from the DWT cycle counter.
 * Register addresses and bits: RM0090 (STM32F405 reference manual), sections 6, 8 and 32.
 */
#include <stdint.h>

#include "fw_hal.h"
#include "dwt_clock.h"
#include "hal_m4.h"

#define REG(addr) (*(volatile uint32_t *)(addr))

#define RCC_AHB1ENR REG(0x40023830u)
#define RCC_APB1ENR REG(0x40023840u)
#define GPIOB_MODER REG(0x40020400u)
#define GPIOB_AFRH REG(0x40020424u)

#define CAN1_BASE 0x40006400u
#define CAN_MCR REG(CAN1_BASE + 0x000u)
#define CAN_MSR REG(CAN1_BASE + 0x004u)
#define CAN_TSR REG(CAN1_BASE + 0x008u)
#define CAN_RF0R REG(CAN1_BASE + 0x00Cu)
#define CAN_BTR REG(CAN1_BASE + 0x01Cu)
#define CAN_TIR(n) REG(CAN1_BASE + 0x180u + 0x10u * (n))
#define CAN_TDTR(n) REG(CAN1_BASE + 0x184u + 0x10u * (n))
#define CAN_TDLR(n) REG(CAN1_BASE + 0x188u + 0x10u * (n))
#define CAN_TDHR(n) REG(CAN1_BASE + 0x18Cu + 0x10u * (n))
#define CAN_RI0R REG(CAN1_BASE + 0x1B0u)
#define CAN_RDT0R REG(CAN1_BASE + 0x1B4u)
#define CAN_RDL0R REG(CAN1_BASE + 0x1B8u)
#define CAN_RDH0R REG(CAN1_BASE + 0x1BCu)
#define CAN_FMR REG(CAN1_BASE + 0x200u)
#define CAN_FM1R REG(CAN1_BASE + 0x204u)
#define CAN_FS1R REG(CAN1_BASE + 0x20Cu)
#define CAN_FFA1R REG(CAN1_BASE + 0x214u)
#define CAN_FA1R REG(CAN1_BASE + 0x21Cu)
#define CAN_F0R1 REG(CAN1_BASE + 0x240u)
#define CAN_F0R2 REG(CAN1_BASE + 0x244u)


#define CPU_HZ 16000000u
#define CYCLES_PER_US (CPU_HZ / 1000000u)
#define INIT_SPIN_LIMIT 1000000u  /* bounded waits for the bxCAN mode changes */


int hal_m4_init(void)
{
    uint32_t spin;

    dwt_clock_start();

    RCC_AHB1ENR |= 1u << 1;   /* GPIOB */
    RCC_APB1ENR |= 1u << 25;  /* CAN1 */
    GPIOB_MODER = (GPIOB_MODER & ~(0xFu << 16)) | (0xAu << 16);      /* PB8, PB9 alternate */
    GPIOB_AFRH = (GPIOB_AFRH & ~0xFFu) | 0x99u;                       /* AF9 = CAN1 */

    CAN_MCR = (CAN_MCR & ~0x2u) | 0x1u;  /* leave sleep, request initialisation */
    for (spin = 0u; (CAN_MSR & 0x1u) == 0u; spin++) {
        if (spin >= INIT_SPIN_LIMIT) {
            return -1;
        }
    }
    CAN_MCR |= (1u << 6) | (1u << 2);  /* ABOM: automatic bus-off recovery; TXFP: FIFO order */
    /* 16 MHz / prescaler 2 = 8 MHz tq clock; 1 + BS1 13 + BS2 2 = 16 tq: 500 kbit/s, 87.5 %. */
    CAN_BTR = (0u << 24) | ((2u - 1u) << 20) | ((13u - 1u) << 16) | (2u - 1u);

    CAN_FMR |= 1u;        /* filter init */
    CAN_FA1R &= ~1u;
    CAN_FS1R |= 1u;       /* filter 0: 32-bit */
    CAN_FM1R &= ~1u;      /* mask mode */
    CAN_F0R1 = 0u;        /* id 0, mask 0: accept everything into FIFO 0 */
    CAN_F0R2 = 0u;
    CAN_FFA1R &= ~1u;
    CAN_FA1R |= 1u;
    CAN_FMR &= ~1u;

    CAN_MCR &= ~0x1u;     /* leave initialisation: join the bus */
    for (spin = 0u; (CAN_MSR & 0x1u) != 0u; spin++) {
        if (spin >= INIT_SPIN_LIMIT) {
            return -1;
        }
    }
    return 0;
}

uint32_t fw_hal_time_us(void)
{
    return dwt_clock_us(CYCLES_PER_US);
}

int fw_hal_send(uint8_t bus, const fw_frame_t *frame)
{
    uint8_t data[FW_FRAME_MAX_LEN] = {0};
    uint32_t tsr = CAN_TSR;
    uint32_t box;
    uint32_t i;

    if (bus != 0u) {
        return -1;  /* one bus: CAN1 */
    }
    if ((tsr & (7u << 26)) == 0u) {
        return -1;  /* all three mailboxes busy */
    }
    box = (tsr >> 24) & 3u;  /* CODE: the next empty mailbox */
    for (i = 0u; i < frame->len && i < FW_FRAME_MAX_LEN; i++) {
        data[i] = frame->data[i];
    }
    CAN_TDTR(box) = frame->len & 0xFu;
    CAN_TDLR(box) = bxcan_pack_word(&data[0]);
    CAN_TDHR(box) = bxcan_pack_word(&data[4]);
    if ((frame->flags & FW_FRAME_EXTENDED) != 0u) {
        CAN_TIR(box) = (frame->id << 3) | (1u << 2) | 1u;
    } else {
        CAN_TIR(box) = (frame->id << 21) | 1u;  /* TXRQ */
    }
    return 0;
}

int fw_hal_recv(uint8_t *bus, fw_frame_t *frame)
{
    uint32_t rir;

    if ((CAN_RF0R & 3u) == 0u) {
        return 0;
    }
    *bus = 0u;
    rir = CAN_RI0R;
    frame->flags = (uint8_t)((((rir & (1u << 2)) != 0u) ? FW_FRAME_EXTENDED : 0u) |
                             (((rir & (1u << 1)) != 0u) ? FW_FRAME_REMOTE : 0u));
    frame->id = ((rir & (1u << 2)) != 0u) ? (rir >> 3) : (rir >> 21);
    frame->len = (uint8_t)(CAN_RDT0R & 0xFu);
    if (frame->len > FW_FRAME_MAX_LEN) {
        frame->len = FW_FRAME_MAX_LEN;
    }
    bxcan_unpack_word(CAN_RDL0R, &frame->data[0]);
    bxcan_unpack_word(CAN_RDH0R, &frame->data[4]);
    CAN_RF0R = 1u << 5;  /* RFOM0: release the entry (a |= would clear FULL0/FOVR0: rc_w1) */
    return 1;
}
