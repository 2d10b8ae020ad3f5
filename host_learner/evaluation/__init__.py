"""The pinned evaluation: a plan of experiments (`plan`), run as `g2p` sessions on simulated
rigs (`runner`), summarised with bootstrap intervals (`summary`, `statistics`)."""
