"""Eclipse Tahu's Sparkplug B schema: ``sparkplug_b.proto`` as published by the Eclipse Tahu project
(Eclipse Public License 2.0, its header kept), and ``sparkplug_b_pb2``, generated from it by
``protoc --proto_path=appliance/outputs/tahu --python_out=appliance/outputs/tahu sparkplug_b.proto``
(a test regenerates it and compares). Do not edit either file by hand.
"""
