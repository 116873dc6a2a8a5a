"""Measurements that are not tests: speed benchmarks and expert success rates."""
