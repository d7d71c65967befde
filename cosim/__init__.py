"""Co-simulation master on fmpy (see docs/architecture.md)."""
