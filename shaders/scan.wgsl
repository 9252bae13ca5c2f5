// Exclusive prefix sum of u32 values, in blocks of 1024 (256 threads x 4 values).
// `block_sums` reduces each block; `scan_blocks` scans inside each block and adds the block's offset
// (the exclusive scan of the block sums, computed by the same two passes one level up).
// Output has n+1 entries: out[n] is the total (written by the thread that holds the last value).

struct Params {
    n: u32,
    has_offsets: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> values: array<u32>;
@group(0) @binding(1) var<storage, read_write> out: array<u32>;
@group(0) @binding(2) var<storage, read> offsets: array<u32>;

var<immediate> params: Params;
var<workgroup> partial: array<u32, 256>;

fn block_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

fn load(i: u32) -> u32 {
    if i < params.n {
        return values[i];
    }
    return 0u;
}

// Inclusive Hillis-Steele scan of `partial` over 256 lanes; returns this lane's inclusive value.
fn workgroup_inclusive_scan(lid: u32, v: u32) -> u32 {
    partial[lid] = v;
    workgroupBarrier();
    var acc = v;
    for (var d = 1u; d < 256u; d = d << 1u) {
        var add = 0u;
        if lid >= d {
            add = partial[lid - d];
        }
        workgroupBarrier();
        acc = acc + add;
        partial[lid] = acc;
        workgroupBarrier();
    }
    return acc;
}

@compute @workgroup_size(256)
fn block_sums(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let block = block_index(wid, nwg);
    let base = block * 1024u + lid * 4u;
    let s = load(base) + load(base + 1u) + load(base + 2u) + load(base + 3u);
    let total = workgroup_inclusive_scan(lid, s);
    if lid == 255u {
        out[block] = total;
    }
}

@compute @workgroup_size(256)
fn scan_blocks(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let block = block_index(wid, nwg);
    let base = block * 1024u + lid * 4u;
    let a = load(base);
    let b = load(base + 1u);
    let c = load(base + 2u);
    let d = load(base + 3u);
    let incl = workgroup_inclusive_scan(lid, a + b + c + d);
    var off = incl - (a + b + c + d);
    if params.has_offsets != 0u {
        off = off + offsets[block];
    }
    let vals = array<u32, 4>(a, b, c, d);
    var run = off;
    for (var k = 0u; k < 4u; k = k + 1u) {
        let i = base + k;
        if i < params.n {
            out[i] = run;
        }
        run = run + vals[k];
        if i + 1u == params.n {
            out[params.n] = run;
        }
    }
}
