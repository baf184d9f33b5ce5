"""Checks a safetensors file by the format's own rules, with the Python standard library only (no torch, no
safetensors package), and lists its tensors: what `safetensors.torch.load_file` needs of strehl's U-Net and SAC
checkpoints. The rules, as the reference reader enforces them: an 8-byte little-endian header length under
100 MB; a UTF-8 JSON object of tensors {"dtype", "shape", "data_offsets": [begin, end]} and an optional
"__metadata__" of strings; each tensor's byte count equal to its shape's product times its dtype's size; the
tensors, in offset order, tiling the data section exactly, from 0 to its end, with no gap and no overlap.
Usage: python3 check_safetensors.py FILE [--sum NAME]   (--sum: print the float32 sum of one tensor)
Exit status 0 when the file follows the rules, 1 (with the broken rule) when not."""
import json
import struct
import sys

DTYPE_BYTES = {"BOOL": 1, "U8": 1, "I8": 1, "F8_E5M2": 1, "F8_E4M3": 1, "I16": 2, "U16": 2, "F16": 2, "BF16": 2,
               "I32": 4, "U32": 4, "F32": 4, "I64": 8, "U64": 8, "F64": 8}
MAX_HEADER = 100_000_000


def check(path):
    """The tensors {name: (dtype, shape, begin, end)} and the data section, or a ValueError naming the rule."""
    with open(path, "rb") as f:
        blob = f.read()
    if len(blob) < 8:
        raise ValueError(f"{len(blob)} bytes: no header length")
    (n,) = struct.unpack("<Q", blob[:8])
    if n > MAX_HEADER or 8 + n > len(blob):
        raise ValueError(f"header length {n} does not fit the file of {len(blob)} bytes")
    header = json.loads(blob[8:8 + n].decode("utf-8"))
    if not isinstance(header, dict):
        raise ValueError("the header is not a JSON object")
    data = blob[8 + n:]
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            if not all(isinstance(k, str) and isinstance(v, str) for k, v in info.items()):
                raise ValueError("__metadata__ must map strings to strings")
            continue
        dtype, shape, (begin, end) = info["dtype"], info["shape"], info["data_offsets"]
        if dtype not in DTYPE_BYTES:
            raise ValueError(f"{name}: unknown dtype {dtype}")
        count = 1
        for d in shape:
            if not isinstance(d, int) or d < 0:
                raise ValueError(f"{name}: shape {shape}")
            count *= d
        if end - begin != count * DTYPE_BYTES[dtype]:
            raise ValueError(f"{name}: offsets [{begin}, {end}] hold {end - begin} bytes, shape {shape} of {dtype} "
                             f"needs {count * DTYPE_BYTES[dtype]}")
        tensors[name] = (dtype, shape, begin, end)
    position = 0
    for name, (_, _, begin, end) in sorted(tensors.items(), key=lambda t: t[1][2]):
        if begin != position:
            raise ValueError(f"{name} starts at byte {begin}, where the tensor before it ends at {position}")
        position = end
    if position != len(data):
        raise ValueError(f"the tensors end at byte {position} of a data section of {len(data)}")
    return tensors, data


def main(argv):
    if len(argv) < 2:
        sys.exit(__doc__)
    try:
        tensors, data = check(argv[1])
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, json.JSONDecodeError) as e:
        print(f"{argv[1]}: not a valid safetensors file: {e}")
        return 1
    print(f"{argv[1]}: valid safetensors, {len(tensors)} tensors, {len(data)} bytes of data")
    if "--sum" in argv:
        name = argv[argv.index("--sum") + 1]
        dtype, shape, begin, end = tensors[name]
        if dtype != "F32":
            sys.exit(f"{name} is {dtype}; --sum reads F32")
        values = struct.unpack(f"<{(end - begin) // 4}f", data[begin:end])
        print(f"sum {name} {sum(values):.9g}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
