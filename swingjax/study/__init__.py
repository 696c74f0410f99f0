"""Studies end to end: study files, the runner, reports and checks, region maps, tuning and plots."""
