"""``replay-batch``: many bags (and long bags in time chunks) replayed in parallel on Ray, resumable.

``plan`` finds the bags, their content keys and their chunks; ``chunk_task`` replays one chunk in a
worker; ``chunk_merge`` joins a bag's chunks into one output bag, continuing the landmarks across the
chunk boundaries; ``runner`` schedules all of it on Ray (a local instance or an existing cluster);
``summary`` writes each bag's report and the table over all bags. Only ``runner`` imports Ray.
"""
