"""Launcher and CLI, configuration and scenarios, MCAP recorder, replay, reports and benchmarks for DMR."""
