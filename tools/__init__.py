"""The edges around the two cores: the `vchain` command line (cli/) over engines in packages by job.

    cli/           the command line: `vchain` and its verbs, the shared argument types
    run/           running a simulation: world, agents and recorder as processes, or the same cores in-process
    recording/     MCAP recordings: recorder, reader, info, recover, playback, the Foxglove channels and live view
    analysis/      what a run's messages say: h:l states, vacancy chains, interference, the pictures
    experiments/   the paper's experiments: batches of trials, statistics, the report, calibration
    bench/         speed: ticks per second, the bare Zenoh floor, the reference fingerprints

A package imports only the packages listed below it (and world, robot_agent); none imports tools.cli. The import
contracts in pyproject.toml hold this.
"""
