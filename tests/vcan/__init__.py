"""The real-SocketCAN (vcan) tests: run in a QEMU VM where the kernel has no CAN."""
