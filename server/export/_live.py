"""Placeholder (filled below)."""

class FoxgloveLive:
    pass
