"""CorAl: are two scans aligned? The differential-entropy score (``entropy``), the scan
pairs it is judged on (``scan_pairs``), CorAl and its baselines as feature scorers
(``scorers``) and the self-supervised alignment classifier over them (``classifier``)."""
