/* The mps2-an386 board's registers: QEMU's model of Arm's MPS2+ with the AN386 FPGA image
 * (Cortex-M4F, 25 MHz system clock). Only this board folder includes it: the firmware never
 * names a register.
 *
 * Peripherals (CMSDK APB, AN386 memory map):
 *   Timer0   0x40000000, IRQ 8
 *   UART0    0x40004000, RX IRQ 0, TX IRQ 1   (the protocol link)
 *   UART1    0x40005000, RX IRQ 2, TX IRQ 3   (the plant link, processor in the loop)
 */
#ifndef MPS2_AN386_H
#define MPS2_AN386_H

#include <stdint.h>

#define MPS2_SYSCLK_HZ 25000000u

#define MPS2_REG(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* CMSDK APB timer: a 32-bit down-counter that reloads from RELOAD and raises its interrupt on
 * reaching zero, so RELOAD = SYSCLK / rate - 1 ticks at `rate`. */
#define TIMER0_BASE 0x40000000u
#define TIMER_CTRL(base) MPS2_REG((base) + 0x00u)
#define TIMER_VALUE(base) MPS2_REG((base) + 0x04u)
#define TIMER_RELOAD(base) MPS2_REG((base) + 0x08u)
#define TIMER_INTCLEAR(base) MPS2_REG((base) + 0x0Cu) /* INTSTATUS on read; write 1 to clear */
#define TIMER_CTRL_ENABLE (1u << 0)
#define TIMER_CTRL_IRQ_ENABLE (1u << 3)
#define TIMER0_IRQ 8u

/* CMSDK APB UART: 8N1, one byte of buffer each way, baud = SYSCLK / BAUDDIV (BAUDDIV >= 16). */
#define UART0_BASE 0x40004000u
#define UART1_BASE 0x40005000u
#define UART_DATA(base) MPS2_REG((base) + 0x00u)
#define UART_STATE(base) MPS2_REG((base) + 0x04u)
#define UART_CTRL(base) MPS2_REG((base) + 0x08u)
#define UART_INTCLEAR(base) MPS2_REG((base) + 0x0Cu) /* INTSTATUS on read; write 1 to clear */
#define UART_BAUDDIV(base) MPS2_REG((base) + 0x10u)
#define UART_STATE_TX_FULL (1u << 0)
#define UART_STATE_RX_FULL (1u << 1)
#define UART_STATE_TX_OVERRUN (1u << 2)
#define UART_STATE_RX_OVERRUN (1u << 3)
#define UART_CTRL_TX_ENABLE (1u << 0)
#define UART_CTRL_RX_ENABLE (1u << 1)
#define UART_CTRL_RX_IRQ_ENABLE (1u << 3)
#define UART_INT_RX (1u << 1)
#define UART0_RX_IRQ 0u
#define UART0_TX_IRQ 1u
#define UART1_RX_IRQ 2u
#define UART1_TX_IRQ 3u

/* Cortex-M4 system control space. */
#define NVIC_ISER(n) MPS2_REG(0xE000E100u + 4u * (n)) /* write 1: enable IRQ 32n + bit */
#define NVIC_ICPR(n) MPS2_REG(0xE000E280u + 4u * (n)) /* write 1: clear pending */
#define MPS2_IRQS 32u /* external interrupts of the AN386 image */

/* SysTick: a 24-bit down-counter at the processor clock (CLKSOURCE 1), here the 25 MHz SYSCLK. */
#define SYST_CSR MPS2_REG(0xE000E010u)
#define SYST_RVR MPS2_REG(0xE000E014u)
#define SYST_CVR MPS2_REG(0xE000E018u)
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_CLKSOURCE (1u << 2)
#define SYST_MASK 0x00FFFFFFu

#endif
