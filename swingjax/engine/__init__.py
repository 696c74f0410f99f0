"""Running many rollouts: sweep names and grids, the chunked/sharded/resumable sweep, Ray, single runs, files, the benchmark and its serial baseline."""
