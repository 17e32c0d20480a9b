"""The wire: the tracker protocol (binary and text), decoding a stream, the `.mtake` take file and
the recorder that writes it from a serial port."""
