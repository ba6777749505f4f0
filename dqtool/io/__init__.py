"""Readers and writers, one module per format, and the suffix dispatch in ``dqtool.io.files``."""
