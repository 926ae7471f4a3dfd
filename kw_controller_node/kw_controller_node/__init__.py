"""The walker's four-state knee-clutch controller, its serial and CAN board adapters, and a board emulator."""
