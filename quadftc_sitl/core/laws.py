"""The built-in control laws' names, in the registry's order, and their titles: what a report
needs of a law, loadable without numba (``quadftc report FLIGHT.mcap``). The laws themselves
(classes, gains, compiled steps) are in ``controllers/``, whose registry ``LAWS`` lists them in
this order; each built-in class takes its title from here (written once)."""

BUILTIN_TITLES = {
    "nn_anftsmc": "NN-ANFTSMC",   # the paper's proposed law
    "anftsmc": "ANFTSMC",
    "asmc": "ASMC",
    "smc": "SMC",
}

# What a flight does with the motor FDI (quadftc run/controller --fdi, a scenario's [fdi] mode,
# a campaign's fdi): nothing; watch and report; watch, report and fly the degraded modes
# (controllers/spin.py's Supervisor). Here, beside the laws' names, so a scenario file is read
# without numba.
FDI_MODES = ("off", "watch", "supervise")
