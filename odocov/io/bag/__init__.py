"""ROS logs: MCAP files, ROS 2 bag directories and ROS 1 bags, read with rosbags.

One module a job, importing rosbags only when a bag is read:

- :mod:`~odocov.io.bag.source`: the open bag (rosbags' AnyReader), its topics and
  type definitions, raw messages through the storage back ends;
- :mod:`~odocov.io.bag.storage` and ``storage_mcap``, ``storage_sqlite3``,
  ``storage_ros1``: the raw back ends, one per storage, behind one protocol
  (``storage_directory``: a compressed bag directory's files through theirs);
- :mod:`~odocov.io.bag.fastdecode`: numeric fields of many raw messages at once;
- :mod:`~odocov.io.bag.selection`: which topics are the encoder input and the reference;
- :mod:`~odocov.io.bag.decode`: the chosen topics decoded into a :class:`~odocov.log.Log`;
- :mod:`~odocov.io.bag.summary`: what ``odocov info`` shows of a bag;
- :mod:`~odocov.io.bag.writer`: a log written as a bag with the rosbags writers.
"""
