/* STM32F405RG: 1 MiB flash, 128 KiB SRAM (SRAM1 112 KiB + SRAM2 16 KiB, contiguous) and
 * 64 KiB core-coupled memory (CCM) at 0x1000_0000.
 *
 * The stack sits at the *bottom* of SRAM and grows down towards 0x2000_0000; .data, .bss (the
 * 80 KiB voxel grid, the RX queue) and the heap-less rest sit above it. A stack overflow then
 * runs off the bottom of SRAM into unmapped/reserved address space and faults, instead of
 * silently overwriting statics (the layout flip-link produces). Under QEMU the fault happens
 * while stacking the exception frame, so QEMU stops with "Lockup" and a register dump.
 *
 * CCM is not used: QEMU 7.2's netduinoplus2 does not map it (it maps 192 KiB of plain SRAM at
 * 0x2000_0000 instead), and this layout has to run there. On a real board CCM is the natural
 * home for the stack (as fast as SRAM for the CPU, never needed by DMA): move STACK to
 * ORIGIN = 0x10000000, LENGTH = 64K and give RAM all 128K; see README "Real board".
 */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K
  STACK : ORIGIN = 0x20000000, LENGTH = 32K
  RAM   : ORIGIN = 0x20008000, LENGTH = 96K
}

/* Full-descending stack from the top of STACK. `_stack_end` bounds cortex-m-rt's `paint-stack`
 * (the region is filled with 0xCCCCCCCC at reset) and the high-water scan in src/stack.rs. */
_stack_start = ORIGIN(STACK) + LENGTH(STACK);
_stack_end = ORIGIN(STACK);
