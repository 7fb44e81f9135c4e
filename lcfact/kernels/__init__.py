"""Compiled twins of the numpy steps and the one module that chooses between them
(ARCHITECTURE.md)."""
