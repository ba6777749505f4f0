"""Hostile-input corpus and fuzzers for dqtool's readers (issue 13, deliverable 7); see docs/fuzzing.md."""
