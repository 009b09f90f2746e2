//! BVH writer: shortest round-trip floats (ryu), so every f64 re-parses bit-exactly.

use std::io::{self, Write};

use crate::types::{Bvh, EndSite, Joint};

/// One step of the hierarchy in file order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Event {
    /// `ROOT` / `JOINT` j opens.
    Open(usize),
    /// End site k (a complete `End Site { OFFSET … }` block).
    EndSite(usize),
    /// The innermost open joint closes.
    Close,
}

/// The hierarchy as a sequence of events, or why the end sites cannot be placed (an end site
/// whose parent was already closed when its slot comes up).
pub(crate) fn layout(
    joints: &[Joint],
    end_sites: &[EndSite],
    slots: &[usize],
) -> Result<Vec<Event>, String> {
    let mut events = Vec::with_capacity(2 * joints.len() + end_sites.len());
    let mut stack: Vec<usize> = Vec::new();
    let mut next_site = 0;
    for i in 0..=joints.len() {
        while next_site < end_sites.len() && slots[next_site] <= i {
            let p = end_sites[next_site].parent;
            if !stack.contains(&p) {
                return Err(format!(
                    "end site {} (parent {}) is listed after joints outside its parent's subtree; list end sites in file order",
                    end_sites[next_site].name, joints[p].name
                ));
            }
            while stack.last() != Some(&p) {
                stack.pop();
                events.push(Event::Close);
            }
            events.push(Event::EndSite(next_site));
            next_site += 1;
        }
        if i == joints.len() {
            break;
        }
        match joints[i].parent {
            None => {
                while stack.pop().is_some() {
                    events.push(Event::Close);
                }
            }
            Some(p) => {
                while stack.last().is_some_and(|&t| t != p) {
                    stack.pop();
                    events.push(Event::Close);
                }
            }
        }
        events.push(Event::Open(i));
        stack.push(i);
    }
    while stack.pop().is_some() {
        events.push(Event::Close);
    }
    Ok(events)
}

/// Append the shortest representation of `v` that parses back to the same f64.
fn push_f64(out: &mut Vec<u8>, buf: &mut ryu::Buffer, v: f64) {
    out.extend_from_slice(buf.format(v).as_bytes());
}

fn push_indent(out: &mut Vec<u8>, depth: usize) {
    out.extend(std::iter::repeat_n(b'\t', depth));
}

fn push_offset(out: &mut Vec<u8>, buf: &mut ryu::Buffer, depth: usize, offset: &[f64; 3]) {
    push_indent(out, depth);
    out.extend_from_slice(b"OFFSET");
    for &v in offset {
        out.push(b' ');
        push_f64(out, buf, v);
    }
    out.push(b'\n');
}

impl Bvh {
    /// Write the file: tab-indented hierarchy, `MOTION`, `Frames:`, `Frame Time:`, one line per
    /// frame. End sites are written as `End Site` blocks, so their names come back as `<parent>_Nub`.
    pub fn write_to<W: Write>(&self, w: &mut W) -> io::Result<()> {
        self.write_header(w, self.num_frames(), self.frame_time)?;
        if self.num_channels() == 0 {
            // Frames without channels: one empty line each.
            return w.write_all(&vec![b'\n'; self.num_frames()]);
        }
        write_frames(w, self.motion(), self.num_channels())
    }

    /// Write everything up to and including the `Frame Time:` line, for `frames` frames of
    /// `frame_time` seconds on this hierarchy: with [`write_frames`], a file written piece by piece
    /// (live recording) has the same bytes as [`Bvh::write_to`] of the whole motion.
    pub fn write_header<W: Write>(
        &self,
        w: &mut W,
        frames: usize,
        frame_time: f64,
    ) -> io::Result<()> {
        let mut buf = ryu::Buffer::new();
        let mut out: Vec<u8> = Vec::with_capacity(64 * 1024);
        out.extend_from_slice(b"HIERARCHY\n");
        // Validated by `Bvh::from_parts`, so the layout exists.
        let events = layout(&self.joints, &self.end_sites, &self.end_site_slots)
            .map_err(io::Error::other)?;
        let mut depth = 0usize;
        for e in events {
            match e {
                Event::Open(j) => {
                    let joint = &self.joints[j];
                    push_indent(&mut out, depth);
                    out.extend_from_slice(if joint.parent.is_none() {
                        b"ROOT "
                    } else {
                        b"JOINT "
                    });
                    out.extend_from_slice(joint.name.as_bytes());
                    out.push(b'\n');
                    push_indent(&mut out, depth);
                    out.extend_from_slice(b"{\n");
                    push_offset(&mut out, &mut buf, depth + 1, &joint.offset);
                    push_indent(&mut out, depth + 1);
                    out.extend_from_slice(format!("CHANNELS {}", joint.channels.len()).as_bytes());
                    for c in &joint.channels {
                        out.push(b' ');
                        out.extend_from_slice(c.name().as_bytes());
                    }
                    out.push(b'\n');
                    depth += 1;
                }
                Event::EndSite(k) => {
                    push_indent(&mut out, depth);
                    out.extend_from_slice(b"End Site\n");
                    push_indent(&mut out, depth);
                    out.extend_from_slice(b"{\n");
                    push_offset(&mut out, &mut buf, depth + 1, &self.end_sites[k].offset);
                    push_indent(&mut out, depth);
                    out.extend_from_slice(b"}\n");
                }
                Event::Close => {
                    depth = depth.saturating_sub(1);
                    push_indent(&mut out, depth);
                    out.extend_from_slice(b"}\n");
                }
            }
        }
        out.extend_from_slice(format!("MOTION\nFrames: {frames}\nFrame Time: ").as_bytes());
        push_f64(&mut out, &mut buf, frame_time);
        out.push(b'\n');
        w.write_all(&out)
    }

    /// The file as bytes (what [`Bvh::write_to`] writes).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        // Writing into a Vec cannot fail.
        let _ = self.write_to(&mut v);
        v
    }
}

impl std::fmt::Display for Bvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&String::from_utf8_lossy(&self.to_bytes()))
    }
}

/// A value and its shortest text (ryu's longest f64 is 24 bytes).
#[derive(Clone, Copy, Default)]
struct Formatted {
    bits: u64,
    len: u8,
    text: [u8; 24],
}

impl Formatted {
    /// The text of `v`: this one's if it holds `v` (the same bits), else `v` formatted into it.
    fn text(&mut self, v: f64, buf: &mut ryu::Buffer) -> &[u8] {
        if self.len == 0 || self.bits != v.to_bits() {
            let s = buf.format(v).as_bytes();
            self.text[..s.len()].copy_from_slice(s);
            self.len = s.len() as u8;
            self.bits = v.to_bits();
        }
        &self.text[..usize::from(self.len)]
    }
}

/// Write motion lines: `motion` holds frames of `channels` values, one line each, every value in
/// the shortest form that parses back to the same f64 (what [`Bvh::write_to`] writes after its
/// header).
pub fn write_frames<W: Write>(w: &mut W, motion: &[f64], channels: usize) -> io::Result<()> {
    let mut buf = ryu::Buffer::new();
    let mut out: Vec<u8> = Vec::with_capacity(64 * 1024);
    // Most channels of a generated file (those the model does not drive) hold one value in every
    // frame: each column keeps its last value's text, copied again while the bits stay the same.
    let mut last = vec![Formatted::default(); channels];
    for frame in motion.chunks_exact(channels.max(1)) {
        for (i, (&v, last)) in frame.iter().zip(&mut last).enumerate() {
            if i > 0 {
                out.push(b' ');
            }
            out.extend_from_slice(last.text(v, &mut buf));
        }
        out.push(b'\n');
        if out.len() >= 60 * 1024 {
            w.write_all(&out)?;
            out.clear();
        }
    }
    w.write_all(&out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn repeated_values_are_written_as_each_value_alone() {
        // Columns that repeat, change, change sign at zero, and hold non-finite values.
        let column = |c: usize, f: usize| match c {
            0 => 0.0,
            1 => [0.0, -0.0][f % 2],
            2 => [1.5, 1.5, 2.0 / 3.0, 1.5][f % 4],
            3 => [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][f % 3],
            _ => 1e-300 * f as f64,
        };
        let (channels, frames) = (5, 9);
        let motion: Vec<f64> = (0..frames)
            .flat_map(|f| (0..channels).map(move |c| column(c, f)))
            .collect();
        let mut got = Vec::new();
        super::write_frames(&mut got, &motion, channels).unwrap();
        let want: String = motion
            .chunks_exact(channels)
            .map(|frame| {
                let values: Vec<String> = frame
                    .iter()
                    .map(|&v| ryu::Buffer::new().format(v).to_string())
                    .collect();
                values.join(" ") + "\n"
            })
            .collect();
        assert_eq!(String::from_utf8(got).unwrap(), want);
    }
}
