//! A serializable description of a package: what `cloudloop-play inspect` prints.

use serde::Serialize;

use crate::meta::{BakeOption, SourceInfo, TransitionRow};
use crate::playback;
use crate::reader::Package;

/// One section as listed by inspect.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SectionInfo {
    pub kind: String,
    pub offset: u64,
    pub length: u64,
}

/// Per-channel storage statistics.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ChannelStats {
    pub name: String,
    pub bits: u8,
    pub scale: f32,
    pub raw_bytes: u64,
    pub stored_bytes: u64,
    /// raw / stored.
    pub compression_ratio: f64,
    /// Chunks per codec name.
    pub codecs: Vec<(String, u64)>,
}

/// Transition statistics.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TransitionStats {
    /// Leaps (targets other than "no leap") per row, averaged over rows of the component.
    pub mean_leaps_per_row: f64,
    pub max_leaps_per_row: usize,
    /// Decision nodes in the kept strongly connected component.
    pub component_nodes: usize,
    /// Distinct frames shown by endless playback.
    pub reachable_frames: u32,
    /// Expected output frames between two real leaps during endless playback:
    /// [`playback::mean_frames_between_leaps`] (from the stationary distribution of the decision
    /// chain); infinite (JSON `null`) when the component never leaps.
    pub expected_segment_length: f64,
}

/// Everything inspect reports. JSON keys are a contract (see the player's README).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Inspection {
    pub format_version: String,
    pub file_bytes: u64,
    pub frames: u32,
    pub dims: [u32; 3],
    pub axis_order: String,
    pub index_origin: [i32; 3],
    pub voxel_size: [f64; 3],
    /// Row-major voxel index → world affine map (format 1.1; derived for 1.0 packages).
    pub index_to_world: [[f64; 4]; 4],
    /// The source grid's background value.
    pub background: f32,
    /// The canonical record of the bake options (empty for 1.0 packages).
    pub bake_options: Vec<BakeOption>,
    pub sun_direction: [f32; 3],
    pub extinction: f32,
    pub interval: u32,
    pub sigma: f64,
    pub sigma_factor: f64,
    pub prune_threshold: f64,
    pub alpha: f64,
    pub window_weights: Vec<f64>,
    pub chunk_slices: u32,
    pub chunks_per_plane: u32,
    pub tool_version: String,
    pub sources: Vec<SourceInfo>,
    pub sections: Vec<SectionInfo>,
    pub channels: Vec<ChannelStats>,
    /// f32 size of the density input (frames × voxels × 4) / file size.
    pub ratio_to_f32_input: f64,
    pub transitions: TransitionStats,
}

impl Inspection {
    pub fn of(p: &Package) -> Inspection {
        let m = p.meta();
        let t = p.transitions();
        let channels = m
            .channels
            .iter()
            .enumerate()
            .map(|(c, info)| {
                let mut raw = 0u64;
                let mut stored = 0u64;
                let mut codecs: Vec<(String, u64)> = Vec::new();
                for f in 0..p.frames() {
                    for k in 0..p.chunks_per_plane() {
                        let ch = p.chunk(f, c, k);
                        raw += ch.record.raw_len as u64;
                        stored += ch.record.stored_len as u64;
                        let name = ch.record.codec.name();
                        match codecs.iter_mut().find(|(n, _)| *n == name) {
                            Some(e) => e.1 += 1,
                            None => codecs.push((name, 1)),
                        }
                    }
                }
                ChannelStats {
                    name: info.kind.name(),
                    bits: info.bits,
                    scale: info.scale,
                    raw_bytes: raw,
                    stored_bytes: stored,
                    compression_ratio: raw as f64 / stored.max(1) as f64,
                    codecs,
                }
            })
            .collect();
        let n = p.frames();
        let comp: Vec<usize> = (0..n).filter(|&i| t.in_component[i]).collect();
        let leaps = |i: usize| {
            t.rows[i]
                .targets
                .iter()
                .filter(|&&j| j as usize != i)
                .count()
        };
        let cn = comp.len().max(1) as f64;
        Inspection {
            format_version: format!("{}.{}", p.header().version_major, p.header().version_minor),
            file_bytes: p.file_len(),
            frames: m.frames,
            dims: m.dims,
            axis_order: m.axis_order.clone(),
            index_origin: m.index_origin,
            voxel_size: m.voxel_size,
            index_to_world: m.index_to_world,
            background: m.background,
            bake_options: m.bake_options.clone(),
            sun_direction: m.sun_direction,
            extinction: m.extinction,
            interval: m.interval,
            sigma: m.transition.sigma,
            sigma_factor: m.transition.sigma_factor,
            prune_threshold: m.transition.prune_threshold,
            alpha: m.transition.alpha,
            window_weights: m.transition.window_weights.clone(),
            chunk_slices: m.chunk_slices,
            chunks_per_plane: m.chunks_per_plane(),
            tool_version: m.tool_version.clone(),
            sources: m.sources.clone(),
            sections: p
                .sections()
                .iter()
                .map(|s| SectionInfo {
                    kind: s.kind_name(),
                    offset: s.offset,
                    length: s.length,
                })
                .collect(),
            channels,
            ratio_to_f32_input: (m.frames as f64 * m.voxel_count() as f64 * 4.0)
                / p.file_len().max(1) as f64,
            transitions: TransitionStats {
                mean_leaps_per_row: comp.iter().map(|&i| leaps(i) as f64).sum::<f64>() / cn,
                max_leaps_per_row: (0..n).map(leaps).max().unwrap_or(0),
                component_nodes: comp.len(),
                reachable_frames: t.reachable_frames,
                expected_segment_length: playback::mean_frames_between_leaps(
                    t,
                    m.interval as usize,
                )
                .unwrap_or(f64::INFINITY),
            },
        }
    }

    /// Human-readable dump (stable: the golden test compares it).
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "cloudloop package, format {}, {} bytes",
            self.format_version, self.file_bytes
        );
        let _ = writeln!(s, "frames          {}", self.frames);
        let _ = writeln!(
            s,
            "dims            {} x {} x {} (x, y, z); arrays {}",
            self.dims[0], self.dims[1], self.dims[2], self.axis_order
        );
        let _ = writeln!(s, "index origin    {:?}", self.index_origin);
        let _ = writeln!(s, "voxel size      {:?}", self.voxel_size);
        let _ = writeln!(s, "index to world  {:?}", self.index_to_world);
        let _ = writeln!(s, "background      {}", self.background);
        let _ = writeln!(s, "sun direction   {:?}", self.sun_direction);
        let _ = writeln!(s, "extinction      {}", self.extinction);
        let _ = writeln!(s, "interval m      {}", self.interval);
        let _ = writeln!(
            s,
            "transitions     sigma {} (= {} x mean D'), prune < {}, alpha {}",
            self.sigma, self.sigma_factor, self.prune_threshold, self.alpha
        );
        let _ = writeln!(s, "window weights  {:?}", self.window_weights);
        let _ = writeln!(
            s,
            "chunks          {} z-slices each, {} per plane",
            self.chunk_slices, self.chunks_per_plane
        );
        let _ = writeln!(s, "tool            {}", self.tool_version);
        let options: Vec<String> = self
            .bake_options
            .iter()
            .map(|o| format!("{}={}", o.key, o.value))
            .collect();
        let _ = writeln!(
            s,
            "bake options    {}",
            if options.is_empty() {
                "(not recorded)".to_string()
            } else {
                options.join(" ")
            }
        );
        let _ = writeln!(s, "sections:");
        for sec in &self.sections {
            let _ = writeln!(
                s,
                "  {:<4} at {:>10}  {:>10} bytes",
                sec.kind, sec.offset, sec.length
            );
        }
        let _ = writeln!(s, "channels:");
        for c in &self.channels {
            let codecs: Vec<String> = c.codecs.iter().map(|(n, k)| format!("{n} x{k}")).collect();
            let _ = writeln!(
                s,
                "  {:<11} {:>2}-bit scale {:e}  {} -> {} bytes ({:.2}x)  {}",
                c.name,
                c.bits,
                c.scale,
                c.raw_bytes,
                c.stored_bytes,
                c.compression_ratio,
                codecs.join(", ")
            );
        }
        let _ = writeln!(s, "f32 input / file  {:.2}", self.ratio_to_f32_input);
        let t = &self.transitions;
        let _ = writeln!(
            s,
            "transition graph   {} component nodes, {} reachable frames, {:.2} leaps/row (max {}), expected segment {:.1} frames",
            t.component_nodes, t.reachable_frames, t.mean_leaps_per_row, t.max_leaps_per_row, t.expected_segment_length
        );
        let _ = writeln!(s, "sources:");
        for (i, src) in self.sources.iter().enumerate() {
            let _ = writeln!(s, "  {i:>5} {} {}", src.hash, src.name);
        }
        s
    }
}

/// The transition table as `cloudloop-play export --transitions` writes it and the Python
/// module's `Package.transitions()` returns it. JSON keys are a contract.
#[derive(Debug, Clone, Serialize)]
pub struct TransitionsExport<'a> {
    pub frames: u32,
    pub interval: u32,
    pub reachable_frames: u32,
    pub in_component: &'a [bool],
    pub rows: &'a [TransitionRow],
}

impl<'a> TransitionsExport<'a> {
    pub fn of(p: &'a Package) -> TransitionsExport<'a> {
        let t = p.transitions();
        TransitionsExport {
            frames: p.meta().frames,
            interval: p.meta().interval,
            reachable_frames: t.reachable_frames,
            in_component: &t.in_component,
            rows: &t.rows,
        }
    }
}
