"""Maps of dynamics: where people walk and which way (intensity per cell and a CLiFF-style
flow mixture, ``mod`` and ``flow``, from timed motion samples, ``samples``), their CLiFF
CSV and XML interchange (``cliff``). Arrays in, arrays out: tracks come as times, ids and
positions; nothing here knows a simulator or a file layout of tracks."""
