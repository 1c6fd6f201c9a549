# Decodes SSL packets with Python's protobuf, the .proto compiled by
# grpcio-tools' protoc: an implementation independent of pcs's prost code.
# Usage: decode_packets.py PROTO_DIR PACKET... (a file whose name holds
# "tracker" is a TrackerWrapperPacket, any other an SSL_WrapperPacket).
# Prints, per packet, whether every required field is set and the message.
import json, os, subprocess, sys, tempfile
from grpc_tools import protoc
proto_dir, packets = sys.argv[1], sys.argv[2:]
out = tempfile.mkdtemp()
if protoc.main(["protoc", "-I" + proto_dir, "--python_out=" + out, "pcs_ssl.proto"]) != 0:
    sys.exit("protoc failed")
sys.path.insert(0, out)
import pcs_ssl_pb2
from google.protobuf.json_format import MessageToDict
result = []
for path in packets:
    data = open(path, "rb").read()
    kind = pcs_ssl_pb2.TrackerWrapperPacket if "tracker" in os.path.basename(path) else pcs_ssl_pb2.SSL_WrapperPacket
    m = kind()
    m.ParseFromString(data)
    # Every required field set, in this message and every one inside it.
    result.append({"initialized": m.IsInitialized(), "errors": m.FindInitializationErrors(),
                   "message": MessageToDict(m, preserving_proto_field_name=True)})
print(json.dumps(result))
