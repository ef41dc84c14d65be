# The real DexYCB release (raw layout, docs/reference.md §4): python -m data_pipeline source=dexycb source.root=/data/dex-ycb
name: dexycb
root: ${oc.env:DEX_YCB_DIR,null}
camera: master        # whose labels_%06d.npz to read: master | index into meta.yml serials | serial
fps: 30               # DexYCB's capture rate
