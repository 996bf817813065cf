#!/usr/bin/python3
"""Copy a d3flow shard without its gt/flow datasets (the largest part of a shard with ground truth: 2 float32 per
pixel and frame). The learnability probe (`d3flow overfit`) measures against poses + depths + dynamic masks only,
so a probe shard sent to the GPU machine does not need them (64 MiB per call).
Usage: scripts/shard_drop_gt_flow.py IN.h5 OUT.h5"""
import sys
import h5py


def main(src, dst):
    with h5py.File(src, "r") as fi, h5py.File(dst, "w") as fo:
        for k, v in fi.attrs.items():
            fo.attrs[k] = v

        def copy(gi, go):
            for k, v in gi.attrs.items():
                go.attrs[k] = v
            for name, obj in gi.items():
                if isinstance(obj, h5py.Group):
                    copy(obj, go.create_group(name))
                elif not (name == "flow" and gi.name.endswith("/gt")):
                    gi.copy(obj, go, name=name)

        copy(fi, fo)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
