"""Running many rollouts: sweep names and grids, the chunked/sharded/resumable sweep, Ray, single runs, the benchmark and its serial baseline."""
