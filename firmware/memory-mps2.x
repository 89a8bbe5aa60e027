/* ARM MPS2 FPGA boards (AN385 Cortex-M3, AN386 Cortex-M4) as QEMU models them:
   4 MiB of code memory at 0 and 4 MiB of SRAM at 0x20000000. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
