/* Board support of the firmware image on mps2-an386: what main.c calls; the control period it
 * hands to board_start_tick runs in the Timer0 interrupt. Registers stay behind this interface. */
#ifndef BOARD_H
#define BOARD_H

#include <stdint.h>

enum board_uart { BOARD_UART_PROTOCOL = 0, BOARD_UART_PLANT = 1 };

/* Exit statuses reported through semihosting. */
enum board_exit_status {
    BOARD_EXIT_OK = 0,
    BOARD_EXIT_FAULT = 3, /* a fault, refused constants, a tick the ISR refused */
    BOARD_EXIT_PLANT = 4  /* processor in the loop: a frame from the plant that does not parse, or a
                             configuration the device refuses */
};

/* UART0 and UART1 at `baud` (8N1, polled: TX and RX enabled, their interrupts off); Timer0 stopped. */
void board_init(uint32_t baud);

/* Timer0's interrupt every 1/`rate_hz` s from now (1 kHz: RELOAD 24999 at 25 MHz), which runs
 * `on_tick`, one control period of the application's (handed in, so the board calls nothing of the
 * application's by name). */
void board_start_tick(uint32_t rate_hz, void (*on_tick)(void));

/* The HAL's inputs and outputs. */
void board_encoder_counts(int32_t counts[3]);
void board_pwm_write(const int32_t duty_q15[3]);

/* One byte out (0) or 1 when the transmitter is still busy; never waits. */
int board_uart_put(enum board_uart uart, uint8_t byte);
/* One byte in (0..255), or -1 when none has arrived; never waits. */
int board_uart_get(enum board_uart uart);

/* Sleep until an interrupt. */
void board_wait_for_interrupt(void);

/* Processor in the loop: from now on no interrupt handler runs (PRIMASK), and a byte arriving on
 * either UART wakes board_wait_for_bytes, which sleeps until one has unless one is already there. */
void board_listen(void);
void board_wait_for_bytes(void);

/* The processor clock's cycles, counting up mod 2^24 from board_cycles_start (SysTick). In QEMU with
 * -icount shift=3 an instruction takes 8 ns of the 40 ns cycle of the 25 MHz clock: a count is five
 * instructions. */
void board_cycles_start(void);
uint32_t board_cycles(void);

/* End the run, reporting `status` to the debugger or emulator through semihosting
 * (SYS_EXIT_EXTENDED). Without a semihosting host the BKPT faults and the core locks up. */
void board_exit(int status) __attribute__((noreturn));

#endif
