"""The kitchen study (:mod:`.study`) and its readings, one module each (each also a command:
``python -m nbdi.experiments.studies.kitchen.NAME --help``)."""
