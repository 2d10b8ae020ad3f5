"""Wire protocol shared by the daemon and the host: envelope, codec, transport, keys."""

__version__ = "0.1.0"
