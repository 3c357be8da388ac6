"""Experiments: configs, tasks, sweeps over seeds on local processes or Ray, the paper's protocol."""
