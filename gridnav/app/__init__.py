"""The application layer: the `gridnav` command, the demo and the reports. It composes the core
(:mod:`gridnav`), :mod:`physics` and :mod:`viz`; nothing below it imports it (docs/design.md)."""
