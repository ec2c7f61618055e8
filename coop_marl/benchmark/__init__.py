"""Benchmarking: episode rollouts and their metrics, the leaderboard, the speed bench, rendering,
and the Ray backend for episodes."""
