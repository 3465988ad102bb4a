@ march=armv4t base=0x00000000

    b 10f              @ reset
    b .                @ undefined
    movs pc, lr        @ SWI: return (2S+1N)
    b .                @ prefetch abort
    b .                @ data abort
    nop
    subs pc, lr, #4    @ IRQ: return
    subs pc, lr, #4    @ FIQ: return
10:
    ldr r7, =0x50000000
ldr r7, =0xE0001000
 str r0, [r7]
 b .
 .ltorg
