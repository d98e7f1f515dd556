"""Shared by every DMR node package: topics, node base, StampSync."""
