"""The foundations, the ground floor (docs/architecture.md): one exception family, MCAP artifacts and
their schemas, checksums and cache, config composition and validation, devices, Foxglove messages,
stop signals, atomic writes, the run-folder lock. They import nothing of the stages above them."""
