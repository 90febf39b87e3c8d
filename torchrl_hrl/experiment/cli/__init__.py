"""The recipes' command line: composing and refusing a command line in one line, the Hydra config
groups, sweep jobs' labels and clocks, and stopping a sweep on a signal."""
