"""The live deployment: radar nodes and a fusion service over an MQTT broker, a web view.

- :mod:`~oracle_radar.service.bus`: topics and the MQTT client (paho-mqtt);
- :mod:`~oracle_radar.service.node`: a radar node, publishing radar messages (the wire
  format of ``formats.md``) from a TI radar's serial port, a TI capture, or a recording
  replayed in real time; points are turned into tracks beside the radar;
- :mod:`~oracle_radar.service.fusion`: the fusion service, the fusion center's push API
  on the bus, recording every message it receives with its arrival time ``rx``, so that
  ``oracle fuse`` of that recording gives exactly the service's output;
- :mod:`~oracle_radar.service.web`: the live web view (a page, JSON, server-sent events);
- :mod:`~oracle_radar.service.broker`: a local broker (mosquitto or amqtt) for tests and
  benchmarks.

Needs the ``live`` extra (``pip install '.[live]'`` in the oracle-radar folder).
"""
