"""Every figure of the project, from records or arrays; matplotlib's object API only (no
pyplot state, no backend switch). ``common`` holds the map layers, colours and the writer."""
