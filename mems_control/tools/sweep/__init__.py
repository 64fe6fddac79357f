"""`mems sweep`: a scenario over a grid or a Monte Carlo of its node parameters.

`spec` parses and validates the sweep (every case checked by the config layer before any
runs), `cases` runs one case (the offline loop of `mems run --offline`, or the loop through
the topics), `engines` runs them serially, on a process pool or on a Dask cluster, `table`
writes the table and its summary, `figures` draws them, `cli` is the command.
"""

#: where the cases can run (`engines.execute`)
ENGINES = ('serial', 'process', 'dask')
