"""Real human preferences, in the browser, during online training (``--teacher human``).

- :mod:`~reedrl.human.config`: ``human.*`` settings;
- :mod:`~reedrl.human.store`: the SQLite store of queries, leases and answers (durable per answer);
- :mod:`~reedrl.human.clips`: clips rendered on demand from stored simulator states (H.264 MP4);
- :mod:`~reedrl.human.server`: the FastAPI labelling server and its one static page;
- :mod:`~reedrl.human.teacher`: the ``human`` teacher the feedback session asks;
- :mod:`~reedrl.human.fit`: the B-Pref teacher parameters that best explain a person's answers.

Everything but ``config`` needs the optional extra: ``pip install 'reedrl[human]'``.
"""
