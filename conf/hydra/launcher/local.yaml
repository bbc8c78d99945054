# Sweep jobs as parallel processes on this machine (hydra-joblib-launcher), the default launcher.
# Each job gets cores // n_jobs torch threads (threads=auto): on 2 cores, two jobs of one thread.
#   python -m sdfrecon +sweep=beta hydra.launcher.n_jobs=4
defaults:
  - joblib

n_jobs: 2             # jobs at once (-1: one per core); lego jobs need ~1-2 GiB each
