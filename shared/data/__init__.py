"""Data: the canonical clip, the loaders of real recordings, and the built-in synthetic corpus."""
