"""The task layer (issue 18, docs/farm.md): renders' frames, solves' takes and compiles' scenes as
independent tasks, run in process or on a Dask cluster, each output committed exactly once and
recorded in a manifest beside it so that a second run does only what changed.

`tasks` is what a task is and what it hashes, `commit` the worker's side (the staged write and
the rename that commits it), `manifest` the client's record of what is done, `cluster` where the
tasks run (Dask only when asked for), `run` the client's loop and `progress` what it shows;
`jobs/` holds the work itself. Dask is imported by `cluster` alone, and only for a cluster.
"""
