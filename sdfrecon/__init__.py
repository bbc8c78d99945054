"""sdfrecon: neural implicit surfaces (SDFs) — sphere tracing, fitting, volume rendering, records."""
__version__ = "0.1.0"
