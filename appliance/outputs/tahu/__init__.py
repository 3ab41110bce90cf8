"""Eclipse Tahu's Sparkplug B schema: ``sparkplug_b.proto`` as published by the Eclipse Tahu project
(Eclipse Public License 2.0, its header kept), and ``sparkplug_b_pb2`` (.py and its .pyi types),
generated from it in this folder by
``protoc --proto_path=. --python_out=. --pyi_out=. sparkplug_b.proto`` (protoc 3.21, Debian's
protobuf-compiler; a test regenerates both and compares). Do not edit them by hand.
"""
