"""Front end: stereo matching at track birth, temporal tracking with loss detection, track management."""
