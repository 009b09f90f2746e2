"""Writes the small seed input of the bundle fuzz target: the first 64 KiB of the default model
bundle (its header and the start of its data). The checkpoint target is seeded with the small
checkpoints of crates/model/tests/fixtures/hostile/ (see scripts/fuzz.sh)."""

with open("../../assets/default.safetensors", "rb") as f:
    head = f.read(65536)
with open("bundle/default-head.safetensors", "wb") as f:
    f.write(head)
