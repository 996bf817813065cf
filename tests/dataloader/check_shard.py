#!/usr/bin/env python3
"""Cross-checks a d3flow shard with h5py against the values our C++ reader produced (expected.npz per sequence).

Usage: check_shard.py SHARD EXPECTED_DIR   (EXPECTED_DIR/<sequence>.npz); exit 0 when everything matches.
"""
import os
import sys

import h5py
import numpy as np


def main():
    shard, exp_dir = sys.argv[1], sys.argv[2]
    with h5py.File(shard, "r") as f:
        fmt = f.attrs["format"]
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        assert fmt == "d3flow-shard", fmt
        assert int(f.attrs["format_version"]) == 1, f.attrs["format_version"]
        names = sorted(f["sequences"].keys())
        expected = sorted(n[:-4] for n in os.listdir(exp_dir) if n.endswith(".npz"))
        assert names == expected, (names, expected)
        for name in names:
            g = f["sequences"][name]
            e = np.load(os.path.join(exp_dir, name + ".npz"))
            for key in e.files:
                path = key.replace("__", "/")
                got = g[path][()]
                want = e[key]
                assert got.shape == want.shape, (name, path, got.shape, want.shape)
                assert got.dtype == want.dtype, (name, path, got.dtype, want.dtype)
                assert np.array_equal(got, want), (name, path)
            prior = g["prior_mask"].attrs["prior"]
            prior = prior.decode() if isinstance(prior, bytes) else prior
            assert prior in ("object", "saliency", "dino"), prior
            assert int(g.attrs["num_frames"]) == g["images"].shape[0]
            assert g["images"].chunks == (1,) + g["images"].shape[1:], g["images"].chunks
            print("h5py: %s ok (%d datasets compared)" % (name, len(e.files)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
