"""Hostile-input corpus and fuzzers for dqtool's readers; see docs/fuzzing.md."""
