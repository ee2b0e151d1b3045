"""JSON Schemas of the files sim2real writes (package data): ``schedule.schema.json`` for export-schedule."""
