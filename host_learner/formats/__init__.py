"""Open formats out of and into the project's files (docs/formats.md).

Out (`g2p export`): a session's or a run's logs as our full CSV (`host_learner.logfile`),
the original rig's 8-column layout (`paper`), MATLAB `.mat` (`matlab`) or Parquet
(`parquet`, the optional `parquet` extra); an inverse map as an `.npz` readable with
numpy alone (`map_npz`). In (`g2p train-map`): our CSV and the original layout
(`reading`). What an export reads is found by `targets`.
"""
