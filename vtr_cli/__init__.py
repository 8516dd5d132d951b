"""vtr: visual teach and repeat with iterative learning control."""

__version__ = "0.1.0"
