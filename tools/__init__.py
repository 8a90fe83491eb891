"""Process entry points and tools: spawner, recorder, analysis, benchmarks, command line."""
