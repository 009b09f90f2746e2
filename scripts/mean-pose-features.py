# Mean-pose "system" for scripts/evaluate-demo.sh (Python standard library only, no numpy).
# usage: mean-pose-features.py OUT_DIR FEATS.npy… — writes OUT_DIR/<name>.npy, every row = the mean over
# all rows of all inputs (float64, C order, as `gesturegen motion encode` writes them).
import struct, sys, os, ast
def read(p):
    b = open(p,'rb').read()
    assert b[:6] == b'\x93NUMPY'
    major = b[6]
    if major == 1:
        hl = struct.unpack('<H', b[8:10])[0]; off = 10
    else:
        hl = struct.unpack('<I', b[8:12])[0]; off = 12
    h = ast.literal_eval(b[off:off+hl].decode('latin1'))
    assert h['descr'] == '<f8' and not h['fortran_order'], h
    shape = h['shape']; n = 1
    for d in shape: n *= d
    data = struct.unpack('<%dd' % n, b[off+hl:off+hl+8*n])
    return shape, data
def write(p, shape, data):
    h = "{'descr': '<f8', 'fortran_order': False, 'shape': (%d, %d), }" % shape
    pad = 64 - (10 + len(h) + 1) % 64
    h = h + ' ' * pad + '\n'
    open(p,'wb').write(b'\x93NUMPY\x01\x00' + struct.pack('<H', len(h)) + h.encode() + struct.pack('<%dd' % len(data), *data))
out = sys.argv[1]; files = sys.argv[2:]
arrs = [read(f) for f in files]
D = arrs[0][0][1]; tot = [0.0]*D; n = 0
for (shape, data) in arrs:
    for i in range(shape[0]):
        for d in range(D): tot[d] += data[i*D+d]
        n += 1
mean = [t/n for t in tot]
for f, (shape, data) in zip(files, arrs):
    write(os.path.join(out, os.path.basename(f)), (shape[0], D), mean*shape[0])
