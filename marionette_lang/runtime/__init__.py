"""The kinematic runtime: pure numpy functions over arrays shaped frames x joints."""
