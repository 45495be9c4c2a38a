"""The engine: the synchronous processing chain from IMU blocks and aiding records to the
:class:`~gyroservice.snapshot.Snapshot` (:mod:`.pipeline`), navigation mode
(:mod:`.navigation`), every re-alignment and refinement decision (:mod:`.realignment`) and
the attitude carried between solutions (:mod:`.follow`). It takes one frozen
:class:`~gyroservice.engine.options.EngineOptions` (built from the validated settings), and imports neither
asyncio, the daemon, the outputs nor the config."""
