//! A walk over a grid's tree topology and leaf data that checks every length field vdb-rs 0.6
//! would allocate from, before vdb-rs runs. vdb-rs sizes buffers from the i64 byte counts of
//! compressed blocks and from Blosc headers; a corrupt count (one flipped bit) asks for hundreds
//! of gigabytes, and a failed allocation aborts the process — no panic guard can catch that.
//! Here every block must fit in the file and hold exactly the values its node needs (the counts
//! OpenVDB writes). The walk mirrors vdb-rs's reader (`read_tree_topology`, `read_tree_data`,
//! `read_compressed`, `read_compressed_data`), reads no values and allocates nothing sized by
//! the file. No vdb-rs here.

use super::header::{GridDesc, Rd, RootInfo, ValueWidth};

const ZIP: u32 = 0x1;
const ACTIVE_MASK: u32 = 0x2;
const BLOSC: u32 = 0x4;
/// `NodeMetaData::NoMaskAndAllVals`: every value stored, whatever the compression.
const ALL_VALS: u8 = 6;

/// What the walk needs about the grid's value encoding.
struct Enc {
    compression: u32,
    /// Bytes per stored value (2 for half floats).
    stored: usize,
    /// Bytes per inactive value (the grid's value type: vdb-rs reads them unconverted).
    inactive: usize,
}

/// Bits of a node mask (`words` u64, little endian) read at the cursor: (set bits ascending,
/// popcount).
fn mask(r: &mut Rd<'_>, words: usize, what: &str) -> Result<(Vec<usize>, usize), String> {
    let bytes = r.take(words * 8, what)?;
    let mut ones = Vec::new();
    for (w, chunk) in bytes.chunks_exact(8).enumerate() {
        let mut v = u64::from_le_bytes(chunk.try_into().expect("8 bytes"));
        while v != 0 {
            ones.push(w * 64 + v.trailing_zeros() as usize);
            v &= v - 1;
        }
    }
    let n = ones.len();
    Ok((ones, n))
}

/// Checks one `read_compressed` block of `num_values` values with `active` of them active.
fn values(
    r: &mut Rd<'_>,
    e: &Enc,
    num_values: usize,
    active: usize,
    what: &str,
) -> Result<(), String> {
    let meta = r.u8(what)?;
    if meta > ALL_VALS {
        return Err(format!(
            "{what}: invalid node metadata {meta} at offset {}",
            r.pos() - 1
        ));
    }
    let inactive = match meta {
        2 | 4 => 1,
        5 => 2,
        _ => 0,
    };
    r.take(inactive * e.inactive, what)?;
    if matches!(meta, 3..=5) {
        r.take(num_values / 8, what)?;
    }
    let count = if e.compression & ACTIVE_MASK != 0 && meta != ALL_VALS {
        active
    } else {
        num_values
    };
    let need = (count * e.stored) as u64;
    if e.compression & (BLOSC | ZIP) == 0 {
        r.take(need as usize, what)?;
        return Ok(());
    }
    let at = r.pos();
    let n = r.u64(what)? as i64;
    let bad = |detail: String| format!("{what}: corrupt block length at offset {at}: {detail}");
    if n <= 0 {
        // Stored uncompressed: -n bytes. vdb-rs allocates -n / size values before reading.
        let raw = n.unsigned_abs();
        if (e.compression & BLOSC != 0 && raw != need) || raw > r.left() as u64 {
            return Err(bad(format!(
                "{raw} stored bytes, the node needs {need} ({} left in the file)",
                r.left()
            )));
        }
        r.take(raw as usize, what)?;
        return Ok(());
    }
    let n = n as u64;
    if n > r.left() as u64 {
        return Err(bad(format!(
            "{n} compressed bytes, {} left in the file (truncated?)",
            r.left()
        )));
    }
    let block = r.take(n as usize, what)?;
    if e.compression & BLOSC != 0 && count > 0 {
        // Blosc header: version, versionlz, flags, typesize, then nbytes (u32) = decoded size.
        let nbytes = block
            .get(4..8)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")) as u64);
        if nbytes != Some(need) {
            return Err(bad(format!(
                "Blosc header declares {nbytes:?} decoded bytes, the node needs {need}"
            )));
        }
    }
    Ok(())
}

/// Walks the topology and leaf data of the grid `desc` (root header already parsed into
/// `root`), checking every block length against the file and the node it belongs to.
pub(in crate::ingest) fn check_blocks(
    b: &[u8],
    desc: &GridDesc,
    root: &RootInfo,
    width: ValueWidth,
) -> Result<(), String> {
    let value = match width {
        ValueWidth::F32 => 4,
        ValueWidth::F64 => 8,
    };
    let e = Enc {
        compression: desc.compression,
        stored: if desc.half { 2 } else { value },
        inactive: value,
    };
    let name = &desc.name;
    let mut r = Rd::at(b, root.header_span.1 as u64)?;
    // Topology: per root child, Node5 (32^3) masks and values, its Node4 (16^3) children's
    // masks and values, and each leaf's value mask. Leaf counts in topology order.
    let mut leaves = 0usize;
    for c in 0..root.children {
        let what = format!("grid '{name}' root child {c} topology");
        r.take(12, &what)?;
        let (children5, _) = mask(&mut r, 512, &what)?;
        let (_, active5) = mask(&mut r, 512, &what)?;
        values(&mut r, &e, 32768, active5, &what)?;
        for _ in &children5 {
            let (children4, _) = mask(&mut r, 64, &what)?;
            let (_, active4) = mask(&mut r, 64, &what)?;
            values(&mut r, &e, 4096, active4, &what)?;
            for _ in &children4 {
                r.take(64, &what)?;
            }
            leaves += children4.len();
        }
    }
    if r.pos() as u64 > desc.block_pos {
        return Err(format!(
            "grid '{name}': topology runs to offset {}, past the leaf data at {}",
            r.pos(),
            desc.block_pos
        ));
    }
    let mut r = Rd::at(b, desc.block_pos)?;
    for l in 0..leaves {
        let what = format!("grid '{name}' leaf {l} data");
        let (_, active) = mask(&mut r, 8, &what)?;
        values(&mut r, &e, 512, active, &what)?;
    }
    Ok(())
}
