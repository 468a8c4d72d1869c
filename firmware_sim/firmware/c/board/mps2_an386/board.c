/* Board support of the firmware image on mps2-an386: Timer0 as the control tick, UART0 and UART1,
 * the HAL's encoder input and PWM output, semihosting exit. */
#include "board.h"

#include "mps2_an386.h"

static uint32_t uart_base(enum board_uart uart)
{
    return uart == BOARD_UART_PLANT ? UART1_BASE : UART0_BASE;
}

static void nvic_enable(uint32_t irq)
{
    NVIC_ICPR(irq / 32u) = 1u << (irq % 32u);
    NVIC_ISER(irq / 32u) = 1u << (irq % 32u);
}

static void uart_init(uint32_t base, uint32_t baud)
{
    uint32_t div = MPS2_SYSCLK_HZ / baud;

    UART_CTRL(base) = 0u;
    UART_BAUDDIV(base) = div < 16u ? 16u : div;
    UART_STATE(base) = UART_STATE_TX_OVERRUN | UART_STATE_RX_OVERRUN; /* write 1 to clear */
    UART_CTRL(base) = UART_CTRL_TX_ENABLE | UART_CTRL_RX_ENABLE;
}

void board_init(uint32_t baud)
{
    TIMER_CTRL(TIMER0_BASE) = 0u;
    TIMER_INTCLEAR(TIMER0_BASE) = 1u;
    uart_init(UART0_BASE, baud);
    uart_init(UART1_BASE, baud);
}

static void (*volatile board_on_tick)(void);

void board_start_tick(uint32_t rate_hz, void (*on_tick)(void))
{
    uint32_t reload = MPS2_SYSCLK_HZ / rate_hz - 1u;

    board_on_tick = on_tick;
    TIMER_CTRL(TIMER0_BASE) = 0u;
    TIMER_RELOAD(TIMER0_BASE) = reload;
    TIMER_VALUE(TIMER0_BASE) = reload;
    TIMER_INTCLEAR(TIMER0_BASE) = 1u;
    nvic_enable(TIMER0_IRQ);
    TIMER_CTRL(TIMER0_BASE) = TIMER_CTRL_ENABLE | TIMER_CTRL_IRQ_ENABLE;
}

/* The vector table's entry for IRQ 8. */
void board_timer0_irq(void)
{
    TIMER_INTCLEAR(TIMER0_BASE) = 1u;
    void (*on_tick)(void) = board_on_tick;
    if (on_tick != 0) {
        on_tick();
    }
}

/* The encoders of this board: none yet, a fixed pose (the arm at rest at zero counts on every joint).
 * The processor-in-the-loop build takes them from the plant's frame on UART1 instead. */
void board_encoder_counts(int32_t counts[3])
{
    counts[0] = 0;
    counts[1] = 0;
    counts[2] = 0;
}

/* The bridges' compare registers of this board: the last duties written, for a debugger to read. */
volatile int32_t board_pwm_duty_q15[3];

void board_pwm_write(const int32_t duty_q15[3])
{
    board_pwm_duty_q15[0] = duty_q15[0];
    board_pwm_duty_q15[1] = duty_q15[1];
    board_pwm_duty_q15[2] = duty_q15[2];
}

int board_uart_put(enum board_uart uart, uint8_t byte)
{
    uint32_t base = uart_base(uart);

    if ((UART_STATE(base) & UART_STATE_TX_FULL) != 0u) {
        return 1;
    }
    UART_DATA(base) = byte;
    return 0;
}

int board_uart_get(enum board_uart uart)
{
    uint32_t base = uart_base(uart);

    if ((UART_STATE(base) & UART_STATE_RX_FULL) == 0u) {
        return -1;
    }
    return (int)(UART_DATA(base) & 0xFFu);
}

void board_listen(void)
{
    __asm__ volatile("cpsid i" ::: "memory"); /* PRIMASK: no handler runs; a pending IRQ still wakes WFI */
    UART_CTRL(UART0_BASE) |= UART_CTRL_RX_IRQ_ENABLE;
    UART_CTRL(UART1_BASE) |= UART_CTRL_RX_IRQ_ENABLE;
    nvic_enable(UART0_RX_IRQ);
    nvic_enable(UART1_RX_IRQ);
}

void board_wait_for_bytes(void)
{
    UART_INTCLEAR(UART0_BASE) = UART_INT_RX;
    UART_INTCLEAR(UART1_BASE) = UART_INT_RX;
    NVIC_ICPR(0) = (1u << UART0_RX_IRQ) | (1u << UART1_RX_IRQ);
    /* a byte that came before the pending bits were cleared raised no new request: look first */
    if ((UART_STATE(UART0_BASE) & UART_STATE_RX_FULL) == 0u && (UART_STATE(UART1_BASE) & UART_STATE_RX_FULL) == 0u) {
        __asm__ volatile("wfi" ::: "memory");
    }
}

void board_cycles_start(void)
{
    SYST_CSR = 0u;
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0u; /* any write clears it; it reloads on the next clock */
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_CLKSOURCE;
}

uint32_t board_cycles(void)
{
    return (SYST_MASK - SYST_CVR) & SYST_MASK; /* counts up, mod 2^24 */
}

void board_wait_for_interrupt(void)
{
    __asm__ volatile("wfi" ::: "memory");
}

/* Arm semihosting: BKPT 0xAB with the operation in r0 and its argument in r1. */
#define SEMIHOSTING_SYS_EXIT_EXTENDED 0x20u
#define SEMIHOSTING_ADP_STOPPED_APPLICATION_EXIT 0x20026u

void board_exit(int status)
{
    static volatile uint32_t block[2]; /* reason, exit status: read by the semihosting host */
    block[0] = SEMIHOSTING_ADP_STOPPED_APPLICATION_EXIT;
    block[1] = (uint32_t)status;
    for (;;) {
        register uint32_t r0 __asm__("r0") = SEMIHOSTING_SYS_EXIT_EXTENDED;
        register volatile uint32_t *r1 __asm__("r1") = block;
        __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    }
}
