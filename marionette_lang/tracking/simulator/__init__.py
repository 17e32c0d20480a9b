"""The simulated suit: a garment of LEDs on a figure, seen by cameras, streamed as the real
tracker would stream it."""
