"""Sweeps and comparisons as Ray Tune trials, on this machine or a cluster.

`space` reads a sweep file (no Ray needed), `trainable` is one trial (one training run through
`agents.train.train`), `runner` starts or joins Ray and writes the results, `engine` runs a list
of compare runs as trials. Ray is imported only inside the functions that need it, so
`import memphis_sumo` and `memphis-sumo --help` never load it.
"""
