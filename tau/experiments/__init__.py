"""The paper's studies in TacAura-Sim, one command each: `python -m tau.experiments table2 seeds=3`.

- `tau.experiments.studies`: the studies as data (rows -> overrides, variants, paper numbers) and the scales.
- `tau.experiments.runner`: Hydra multiruns of train.py / eval.py underneath, resumable.
- `tau.experiments.tables`: result files -> tables (paper layout), statistics (`tau.experiments.stats`), bars.
- `tau.experiments.readme`: the README's results section, generated from the committed result files.
"""
