"""The maths in numpy, on arrays: no file formats, no compiled code (ARCHITECTURE.md)."""
