/* QEMU mps2-an386 (Cortex-M4F): 4 MiB SSRAM1 at 0x0 holds the image (the board's "flash"),
   4 MiB SSRAM2/3 at 0x20000000 is the data RAM. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
