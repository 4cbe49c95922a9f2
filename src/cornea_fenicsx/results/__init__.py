"""What a run writes, each file atomically: tables and arrays (files.py), figures (plots.py),
ParaView fields (vtk.py, fields.py), the export format and the restart file."""
