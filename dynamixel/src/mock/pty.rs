//! Serving a MockBus on a pseudo-terminal.
