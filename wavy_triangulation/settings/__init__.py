"""The package's settings, without ROS: one table of every parameter (:mod:`.table`), parameter
files (:mod:`.parameter_file`), topic names checked by rcl's rules (:mod:`.topic_name`), and the
values validated once into typed settings (:mod:`.settings`: ``load_settings``,
``settings_from_dotted``). The documentation's settings table comes from :mod:`.docs`.

Nothing is imported here, so that any module may take its defaults from :mod:`.table` without
an import cycle.
"""
