"""gRPC code generated from ../../proto by ``python/generate_proto.py`` (checked current by a test)."""
