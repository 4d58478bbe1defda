"""``replay-batch``: many bags (and long bags in time chunks) replayed in parallel on Ray, resumable.

``plan`` finds the bags, their content keys and their chunks; ``chunk_task`` replays one chunk in a
worker; ``chunk_merge`` joins a bag's chunks in order, each later chunk's landmarks under new ids;
``bag_output`` writes a bag's output bag; ``runner`` schedules all of it on Ray (a local instance or an existing cluster);
``summary`` writes each bag's report and the table over all bags. Only ``runner`` imports Ray.
"""
