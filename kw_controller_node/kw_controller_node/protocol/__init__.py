"""The board protocols: message objects, the serial framing and the CAN mapping (``docs/board-protocol.md``)."""
