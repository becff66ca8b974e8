"""Backends that run a TRAIL job: `local` (processes + shared memory on one machine)."""
