"""Board adapters: one interface (:mod:`.base`), a serial and a CAN implementation."""
