"""Map quality: log-odds occupancy grids from laser scans and the defects of corrupted poses
(``build``), injected defects and their scores (``defects``), the reference-free patch VAE
(``vae``, its network ``vae_net``, the scene reference ``context``), the learned defect
detector (``detector``), flagged regions (``regions``), what a map-only method can observe
(``observability``) and the torch checkpoints of these models (``checkpoints``)."""
