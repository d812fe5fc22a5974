/* hal_m4.h - board bring-up of the STM32F405 port (the fw_hal_* calls are in fw_hal.h). */
#ifndef HAL_M4_H
#define HAL_M4_H

/* Clocks, pins, bxCAN at 500 kbit/s, cycle counter. Returns 0, or -1 if bxCAN did not
 * change mode (no transceiver / bus). */
int hal_m4_init(void);

#endif /* HAL_M4_H */
