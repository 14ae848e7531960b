//! Pose-corrective directions stored for the pose blend (step 3 of LBS), vertex-blocked and
//! block-sparse.
//!
//! The file layout is `posedirs[3V][9 (J − 1)]` (per vertex coordinate, the `vec(R_j − I)` features
//! of joints `1..J`). Here each vertex owns one contiguous run of 27-float *blocks*, one block per
//! non-root joint `j`, laid out `[m][c]` (`block[3 m + c] = posedirs[3 v + c][9 j + m]`). So:
//! - joints at rest (all 9 features exactly zero, e.g. hands, jaw and eyes in a body fit) are skipped
//!   as whole blocks, and consecutive rotated joints are one contiguous stream per vertex;
//! - blocks that are exactly zero in the file are detected at load time and not stored
//!   (block-sparse; exact, and free when the file is dense: then every vertex is "dense");
//! - a vertex subset touches only its own vertices' bytes (the fitter poses ~2000 of 10475);
//! - the blocks are stored in *groups* of consecutive joints (for SMPL-X names: the 21 body joints,
//!   then jaw/eyes/hands), each group vertex-major on its own, so a body-only pose streams one
//!   contiguous array. The price: a pose that rotates both groups reads two segments per vertex,
//!   which costs a little on a sparse vertex subset (`cargo bench --bench body` measures both).
//!
//! Accumulation is `f32` in 24 lanes (lane `l` ↔ coordinate `l mod 3`), the same operation order
//! with or without AVX2 (no FMA contraction), so results do not depend on the CPU. Optional `f16`
//! storage ([`PosePrecision::F16`]) halves the bytes read; it is an explicit opt-in and *not* exact
//! (see `tests/body.rs` and the benchmark for its measured error).

/// Storage precision of the pose-corrective directions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PosePrecision {
    /// The file's values as `f32` (exact; the default).
    #[default]
    F32,
    /// IEEE half precision (round to nearest even): half the bytes, ~2⁻¹¹ relative error per entry.
    F16,
}

impl std::str::FromStr for PosePrecision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "f32" => Ok(PosePrecision::F32),
            "f16" => Ok(PosePrecision::F16),
            _ => Err(format!("unknown pose-corrective precision `{s}` (f32 or f16)")),
        }
    }
}

/// Floats per (vertex, joint) block: 9 features × 3 coordinates.
pub const BLOCK: usize = 27;
/// Accumulator lanes (a multiple of 3 and of the SIMD width 8).
const LANES: usize = 24;

use super::lbs::VertexSet;

#[derive(Clone, Debug, PartialEq)]
enum Data {
    F32(Vec<f32>),
    F16(Vec<u16>),
}

/// Pose-corrective directions, vertex-blocked and block-sparse (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseDirs {
    num_vertices: usize,
    /// Non-root joints (`num_pose_features / 9`); 0 = no pose correctives.
    num_blocks: usize,
    /// Groups of consecutive joint blocks `[s, e)`, each stored vertex-major on its own (group
    /// after group), so a pose that rotates only one group's joints reads one contiguous stream.
    groups: Vec<(usize, usize)>,
    /// `group_of[j]`: the group of joint block `j`.
    group_of: Vec<u8>,
    /// Vertex `v`'s stored blocks of group `g` are slots `start[g (V + 1) + v]..start[g (V + 1) + v + 1]`.
    start: Vec<u32>,
    /// Joint block of every slot.
    slot_joint: Vec<u16>,
    data: Data,
}

/// Where the pose-corrective work of one call goes (for cost reports).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseDirsStats {
    pub num_vertices: usize,
    pub num_blocks: usize,
    /// Stored (non-zero) blocks; `num_vertices · num_blocks` when dense.
    pub stored_blocks: usize,
    pub bytes_per_value: usize,
}

impl PoseDirs {
    /// No pose correctives.
    pub fn empty(num_vertices: usize) -> PoseDirs {
        PoseDirs {
            num_vertices,
            num_blocks: 0,
            groups: Vec::new(),
            group_of: Vec::new(),
            start: Vec::new(),
            slot_joint: Vec::new(),
            data: Data::F32(Vec::new()),
        }
    }

    /// From the file layout `[3V][9 · num_blocks]`, dropping blocks that are exactly zero.
    /// `data.len()` must be `3 · num_vertices · 9 · num_blocks` (checked by the caller).
    pub fn from_vertex_major(data: &[f32], num_vertices: usize, num_blocks: usize) -> PoseDirs {
        PoseDirs::from_vertex_major_grouped(data, num_vertices, num_blocks, &[(0, num_blocks)])
    }

    /// Like [`PoseDirs::from_vertex_major`], storing each group of consecutive joint blocks
    /// (`[s, e)`, covering `0..num_blocks` in order) separately; other `groups` mean one group.
    pub fn from_vertex_major_grouped(data: &[f32], num_vertices: usize, num_blocks: usize, groups: &[(usize, usize)]) -> PoseDirs {
        if num_blocks == 0 {
            return PoseDirs::empty(num_vertices);
        }
        let valid = !groups.is_empty()
            && groups.len() < 256
            && groups[0].0 == 0
            && groups.last().map(|g| g.1) == Some(num_blocks)
            && groups.iter().all(|g| g.0 < g.1)
            && groups.windows(2).all(|w| w[0].1 == w[1].0);
        let groups: Vec<(usize, usize)> = if valid { groups.to_vec() } else { vec![(0, num_blocks)] };
        let p = 9 * num_blocks;
        debug_assert_eq!(data.len(), 3 * num_vertices * p);
        let mut start = Vec::with_capacity(groups.len() * (num_vertices + 1));
        let mut slot_joint = Vec::new();
        let mut out = Vec::with_capacity(data.len());
        let mut block = [0f32; BLOCK];
        for &(gs, ge) in &groups {
            start.push((out.len() / BLOCK) as u32);
            for v in 0..num_vertices {
                for j in gs..ge {
                    for m in 0..9 {
                        for c in 0..3 {
                            block[3 * m + c] = data[(3 * v + c) * p + 9 * j + m];
                        }
                    }
                    if block.iter().all(|&x| x == 0.0) {
                        continue;
                    }
                    out.extend_from_slice(&block);
                    slot_joint.push(j as u16);
                }
                start.push((out.len() / BLOCK) as u32);
            }
        }
        out.shrink_to_fit();
        let mut group_of = vec![0u8; num_blocks];
        for (g, &(gs, ge)) in groups.iter().enumerate() {
            group_of[gs..ge].iter_mut().for_each(|x| *x = g as u8);
        }
        PoseDirs {
            num_vertices,
            num_blocks,
            groups,
            group_of,
            start,
            slot_joint,
            data: Data::F32(out),
        }
    }

    /// The groups of joint blocks stored separately.
    pub fn groups(&self) -> &[(usize, usize)] {
        &self.groups
    }

    /// The same directions back in the file layout `[3V][9 · num_blocks]` (zeros where not stored),
    /// as `f32` (f16 storage is widened exactly).
    pub fn to_vertex_major(&self) -> Vec<f32> {
        let p = 9 * self.num_blocks;
        let mut out = vec![0f32; 3 * self.num_vertices * p];
        let mut block = [0f32; BLOCK];
        for v in 0..self.num_vertices {
            for slot in self.all_slots(v) {
                let j = self.slot_joint[slot] as usize;
                self.read_slot(slot, &mut block);
                for m in 0..9 {
                    for c in 0..3 {
                        out[(3 * v + c) * p + 9 * j + m] = block[3 * m + c];
                    }
                }
            }
        }
        out
    }

    /// Converts the storage (f32 → f16 rounds to nearest even; f16 → f32 is exact).
    /// Values beyond f16's range (|x| > 65504) are an error.
    pub fn with_precision(mut self, precision: PosePrecision) -> Result<PoseDirs, String> {
        self.data = match (self.data, precision) {
            (Data::F32(d), PosePrecision::F16) => {
                if let Some((i, x)) = d.iter().enumerate().find(|(_, x)| x.abs() > 65504.0) {
                    return Err(format!("value {x} (stored entry {i}) is out of float16 range"));
                }
                Data::F16(d.iter().map(|&x| f32_to_f16(x)).collect())
            }
            (Data::F16(d), PosePrecision::F32) => Data::F32(d.iter().map(|&h| f16_to_f32(h)).collect()),
            (d, _) => d,
        };
        Ok(self)
    }

    pub fn precision(&self) -> PosePrecision {
        match self.data {
            Data::F32(_) => PosePrecision::F32,
            Data::F16(_) => PosePrecision::F16,
        }
    }

    pub fn num_blocks(&self) -> usize {
        self.num_blocks
    }

    pub fn stats(&self) -> PoseDirsStats {
        PoseDirsStats {
            num_vertices: self.num_vertices,
            num_blocks: self.num_blocks,
            stored_blocks: self.slot_joint.len(),
            bytes_per_value: match self.data {
                Data::F32(_) => 4,
                Data::F16(_) => 2,
            },
        }
    }

    /// Bytes of directions one pose blend over `vertices` reads when the joint blocks flagged in
    /// `active` are rotated (the memory traffic that bounds its speed).
    pub fn bytes_read(&self, vertices: impl Iterator<Item = usize>, active: &[bool]) -> usize {
        let per_block = BLOCK * self.stats().bytes_per_value;
        vertices
            .map(|v| {
                self.all_slots(v)
                    .filter(|&s| active.get(self.slot_joint[s] as usize) == Some(&true))
                    .count()
            })
            .sum::<usize>()
            * per_block
    }

    /// Slots of vertex `v` in group `g`.
    #[inline]
    fn slots(&self, g: usize, v: usize) -> std::ops::Range<usize> {
        let k = g * (self.num_vertices + 1) + v;
        self.start[k] as usize..self.start[k + 1] as usize
    }

    /// Every slot of vertex `v`, group after group.
    fn all_slots(&self, v: usize) -> impl Iterator<Item = usize> + '_ {
        (0..self.groups.len()).flat_map(move |g| self.slots(g, v))
    }

    #[inline]
    fn read_slot(&self, slot: usize, out: &mut [f32; BLOCK]) {
        let span = slot * BLOCK..(slot + 1) * BLOCK;
        match &self.data {
            Data::F32(d) => out.copy_from_slice(&d[span]),
            Data::F16(d) => {
                for (o, &h) in out.iter_mut().zip(&d[span]) {
                    *o = f16_to_f32(h);
                }
            }
        }
    }

    /// Block of (vertex `v`, non-root joint block `j`) as `f32`, `block[3 m + c]`; `false` (and
    /// `out` untouched) when that block is exactly zero.
    #[inline]
    pub fn block(&self, v: usize, j: usize, out: &mut [f32; BLOCK]) -> bool {
        match self.slot_of(v, j) {
            Some(s) => {
                self.read_slot(s, out);
                true
            }
            None => false,
        }
    }

    /// Calls `f` with the block of (vertex `v`, non-root joint block `j`) (`block[3 m + c]`; f32
    /// storage without a copy); `None` when that block is exactly zero.
    #[inline(always)]
    pub fn with_block<R>(&self, v: usize, j: usize, f: impl FnOnce(&[f32; BLOCK]) -> R) -> Option<R> {
        let slot = self.slot_of(v, j)?;
        match &self.data {
            Data::F32(d) => {
                let Ok(b) = <&[f32; BLOCK]>::try_from(&d[slot * BLOCK..(slot + 1) * BLOCK]) else {
                    unreachable!("blocks have BLOCK values")
                };
                Some(f(b))
            }
            Data::F16(_) => {
                let mut b = [0f32; BLOCK];
                self.read_slot(slot, &mut b);
                Some(f(&b))
            }
        }
    }

    #[inline]
    fn slot_of(&self, v: usize, j: usize) -> Option<usize> {
        let g = self.group_of[j] as usize;
        let (gs, ge) = self.groups[g];
        let slots = self.slots(g, v);
        if slots.len() == ge - gs {
            Some(slots.start + j - gs)
        } else {
            self.slot_joint[slots.clone()]
                .binary_search(&(j as u16))
                .ok()
                .map(|k| slots.start + k)
        }
    }

    /// Adds the pose-corrective offset of every vertex of `set` to `out` (`[3 · set.len()]`,
    /// x y z per vertex in `set` order). `plan` comes from [`PosePlan::new`].
    pub fn add_offsets(&self, plan: &PosePlan, set: VertexSet, out: &mut [f64]) {
        if plan.ranges.is_empty() || self.num_blocks == 0 {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("f16c") {
                // SAFETY: the CPU has AVX2 and F16C (checked just above).
                unsafe { self.add_offsets_avx2(plan, set, out) };
                return;
            }
        }
        self.add_offsets_portable(plan, set, out);
    }

    /// The portable kernel (what [`PoseDirs::add_offsets`] runs without AVX2): the same sums in the
    /// same order, so both give bit-identical results.
    pub fn add_offsets_portable(&self, plan: &PosePlan, set: VertexSet, out: &mut [f64]) {
        if plan.ranges.is_empty() || self.num_blocks == 0 {
            return;
        }
        let mut wide = [0f32; LANES];
        for k in 0..set.len_of(self.num_vertices) {
            let v = set.index(k);
            let mut acc = Acc::default();
            self.visit_segments(v, plan, |start, g| match &self.data {
                Data::F32(d) => acc.add_portable(&d[start..start + g.len()], g),
                Data::F16(d) => {
                    for (src, g) in d[start..start + g.len()].chunks(LANES).zip(g.chunks(LANES)) {
                        for (o, &h) in wide.iter_mut().zip(src) {
                            *o = f16_to_f32(h);
                        }
                        acc.add_portable(&wide[..src.len()], g);
                    }
                }
            });
            acc.finish_into(&mut out[3 * k..3 * k + 3]);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,f16c")]
    unsafe fn add_offsets_avx2(&self, plan: &PosePlan, set: VertexSet, out: &mut [f64]) {
        let n = set.len_of(self.num_vertices);
        for k in 0..n {
            let v = set.index(k);
            if k + PREFETCH_AHEAD < n {
                self.prefetch(plan, set.index(k + PREFETCH_AHEAD));
            }
            let mut acc = Acc::default();
            self.visit_segments(v, plan, |start, g| match &self.data {
                // SAFETY: AVX2 and F16C are enabled on this function.
                Data::F32(d) => unsafe { acc.add_avx2(&d[start..start + g.len()], g) },
                // SAFETY: as above.
                Data::F16(d) => unsafe { acc.add_avx2_f16c(&d[start..start + g.len()], g) },
            });
            acc.finish_into(&mut out[3 * k..3 * k + 3]);
        }
    }

    /// Calls `f(first element, multipliers)` for every stored run of rotated joint blocks of `v`.
    #[inline(always)]
    fn visit_segments(&self, v: usize, plan: &PosePlan, mut f: impl FnMut(usize, &[f32])) {
        for (g, &(gs, ge)) in self.groups.iter().enumerate() {
            let slots = self.slots(g, v);
            if slots.len() == ge - gs {
                let base = slots.start * BLOCK;
                for &(s, e) in &plan.ranges {
                    let (s, e) = (s.max(gs), e.min(ge));
                    if s < e {
                        f(base + (s - gs) * BLOCK, &plan.g[s * BLOCK..e * BLOCK]);
                    }
                }
            } else {
                for slot in slots {
                    let j = self.slot_joint[slot] as usize;
                    if plan.active[j] {
                        f(slot * BLOCK, &plan.g[j * BLOCK..(j + 1) * BLOCK]);
                    }
                }
            }
        }
    }

    /// Asks the CPU to start loading vertex `v`'s rotated blocks (each vertex's data is its own
    /// stream: without this every vertex starts with a full memory latency).
    #[inline]
    pub fn prefetch(&self, plan: &PosePlan, v: usize) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            let (ptr, size) = match &self.data {
                Data::F32(d) => (d.as_ptr() as *const i8, 4),
                Data::F16(d) => (d.as_ptr() as *const i8, 2),
            };
            self.visit_segments(v, plan, |first, g| {
                let (b0, b1) = (first * size, (first + g.len()) * size);
                let mut b = b0 & !63;
                while b < b1 {
                    // SAFETY: `b` lies inside the data buffer (a prefetch never faults anyway).
                    unsafe { _mm_prefetch::<_MM_HINT_T0>(ptr.add(b)) };
                    b += 64;
                }
            });
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (plan, v);
    }
}

/// `Σ a[i] g[i]` grouped by `i mod 3`, with the pose-blend kernel (AVX2 when the CPU has it).
pub fn dot3(a: &[f32], g: &[f32]) -> [f32; 3] {
    let mut acc = Acc::default();
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { acc.add_avx2(a, g) };
            let mut out = [0.0; 3];
            acc.finish_into(&mut out);
            return out.map(|x| x as f32);
        }
    }
    acc.add_portable(a, g);
    let mut out = [0.0; 3];
    acc.finish_into(&mut out);
    out.map(|x| x as f32)
}

/// Vertices ahead of the current one whose data the kernel prefetches.
const PREFETCH_AHEAD: usize = 2;

/// Per-call data of the pose blend: which joint blocks are rotated and the features spread to the
/// block layout (`g[27 j + 3 m + c] = feature[9 j + m]`).
#[derive(Clone, Debug, Default)]
pub struct PosePlan {
    /// Runs `[s, e)` of consecutive rotated joint blocks.
    pub ranges: Vec<(usize, usize)>,
    pub active: Vec<bool>,
    pub g: Vec<f32>,
}

impl PosePlan {
    /// From the pose features `vec(R_j − I)` of joints `1..J` (9 per joint).
    pub fn new(features: &[f32]) -> PosePlan {
        let nb = features.len() / 9;
        let mut plan = PosePlan {
            ranges: Vec::new(),
            active: vec![false; nb],
            g: vec![0.0; BLOCK * nb],
        };
        for (j, f) in features.chunks_exact(9).enumerate() {
            if f.iter().all(|&x| x == 0.0) {
                continue;
            }
            plan.active[j] = true;
            match plan.ranges.last_mut() {
                Some(last) if last.1 == j => last.1 = j + 1,
                _ => plan.ranges.push((j, j + 1)),
            }
            for m in 0..9 {
                for c in 0..3 {
                    plan.g[BLOCK * j + 3 * m + c] = f[m];
                }
            }
        }
        plan
    }
}

/// 24 partial sums; lane `l` belongs to coordinate `l mod 3` (every segment starts at a multiple
/// of 3, so the segment's element `i` lands in lane `i mod 24` and coordinate `i mod 3`). Each
/// lane is a multiply then an add (no FMA), in the same order on every path.
#[derive(Clone, Copy, Default)]
struct Acc {
    lanes: [f32; LANES],
    tail: [f32; 3],
}

impl Acc {
    #[inline(always)]
    fn add_portable(&mut self, a: &[f32], g: &[f32]) {
        let n = a.len().min(g.len());
        let (a, g) = (&a[..n], &g[..n]);
        let mut ca = a.chunks_exact(LANES);
        let mut cg = g.chunks_exact(LANES);
        for (x, y) in (&mut ca).zip(&mut cg) {
            for l in 0..LANES {
                self.lanes[l] += x[l] * y[l];
            }
        }
        self.add_tail(ca.remainder(), cg.remainder());
    }

    #[inline(always)]
    fn add_tail(&mut self, a: &[f32], g: &[f32]) {
        for (i, (x, y)) in a.iter().zip(g).enumerate() {
            self.tail[i % 3] += x * y;
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn add_avx2(&mut self, a: &[f32], g: &[f32]) {
        use std::arch::x86_64::{_mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_storeu_ps};
        let n = a.len().min(g.len());
        let chunks = n / LANES;
        let (pa, pg, pl) = (a.as_ptr(), g.as_ptr(), self.lanes.as_mut_ptr());
        // SAFETY: every load is at an offset below `chunks · LANES ≤ n` of slices with at least
        // `n` elements; `lanes` has LANES = 24 = 3 · 8 elements.
        unsafe {
            let (mut s0, mut s1, mut s2) = (_mm256_loadu_ps(pl), _mm256_loadu_ps(pl.add(8)), _mm256_loadu_ps(pl.add(16)));
            for k in 0..chunks {
                let o = k * LANES;
                s0 = _mm256_add_ps(s0, _mm256_mul_ps(_mm256_loadu_ps(pa.add(o)), _mm256_loadu_ps(pg.add(o))));
                s1 = _mm256_add_ps(s1, _mm256_mul_ps(_mm256_loadu_ps(pa.add(o + 8)), _mm256_loadu_ps(pg.add(o + 8))));
                s2 = _mm256_add_ps(s2, _mm256_mul_ps(_mm256_loadu_ps(pa.add(o + 16)), _mm256_loadu_ps(pg.add(o + 16))));
            }
            _mm256_storeu_ps(pl, s0);
            _mm256_storeu_ps(pl.add(8), s1);
            _mm256_storeu_ps(pl.add(16), s2);
        }
        self.add_tail(&a[chunks * LANES..n], &g[chunks * LANES..n]);
    }

    /// [`Acc::add_avx2`] on f16 data, widened 8 at a time (exact) with F16C.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,f16c")]
    unsafe fn add_avx2_f16c(&mut self, a: &[u16], g: &[f32]) {
        use std::arch::x86_64::{
            __m128i, _mm256_add_ps, _mm256_cvtph_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_storeu_ps, _mm_loadu_si128,
        };
        let n = a.len().min(g.len());
        let chunks = n / LANES;
        let (pa, pg, pl) = (a.as_ptr(), g.as_ptr(), self.lanes.as_mut_ptr());
        // SAFETY: as in `add_avx2`; each 128-bit load reads 8 u16 below `chunks · LANES ≤ n`.
        unsafe {
            let h = |o: usize| _mm256_cvtph_ps(_mm_loadu_si128(pa.add(o) as *const __m128i));
            let (mut s0, mut s1, mut s2) = (_mm256_loadu_ps(pl), _mm256_loadu_ps(pl.add(8)), _mm256_loadu_ps(pl.add(16)));
            for k in 0..chunks {
                let o = k * LANES;
                s0 = _mm256_add_ps(s0, _mm256_mul_ps(h(o), _mm256_loadu_ps(pg.add(o))));
                s1 = _mm256_add_ps(s1, _mm256_mul_ps(h(o + 8), _mm256_loadu_ps(pg.add(o + 8))));
                s2 = _mm256_add_ps(s2, _mm256_mul_ps(h(o + 16), _mm256_loadu_ps(pg.add(o + 16))));
            }
            _mm256_storeu_ps(pl, s0);
            _mm256_storeu_ps(pl.add(8), s1);
            _mm256_storeu_ps(pl.add(16), s2);
        }
        // Tail: widen 8 at a time through a small buffer (exact), then the scalar sums.
        let (ta, tg) = (&a[chunks * LANES..n], &g[chunks * LANES..n]);
        let mut wide = [0f32; 8];
        for (q, (xa, xg)) in ta.chunks(8).zip(tg.chunks(8)).enumerate() {
            let mut h8 = [0u16; 8];
            h8[..xa.len()].copy_from_slice(xa);
            // SAFETY: `h8` holds 8 u16 and `wide` 8 f32.
            unsafe { _mm256_storeu_ps(wide.as_mut_ptr(), _mm256_cvtph_ps(_mm_loadu_si128(h8.as_ptr() as *const __m128i))) };
            for (l, (x, y)) in wide.iter().zip(xg).enumerate() {
                self.tail[(8 * q + l) % 3] += x * y;
            }
        }
    }

    /// Adds the three coordinate sums to `out`.
    #[inline(always)]
    fn finish_into(&self, out: &mut [f64]) {
        let mut o = self.tail;
        for (l, x) in self.lanes.iter().enumerate() {
            o[l % 3] += x;
        }
        for c in 0..3 {
            out[c] += o[c] as f64;
        }
    }
}

/// IEEE binary16 → binary32 (exact).
#[inline]
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h as u32) & 0x8000) << 16;
    let exp = ((h >> 10) & 0x1f) as u32;
    let mant = (h & 0x3ff) as u32;
    let bits = match (exp, mant) {
        (0, 0) => sign,
        (0, m) => {
            // Subnormal: normalise.
            let shift = m.leading_zeros() - 21; // bring the leading 1 to bit 10
            let m = (m << shift) & 0x3ff;
            let e = 127 - 15 + 1 - shift;
            sign | (e << 23) | (m << 13)
        }
        (0x1f, m) => sign | 0x7f80_0000 | (m << 13),
        (e, m) => sign | ((e + 127 - 15) << 23) | (m << 13),
    };
    f32::from_bits(bits)
}

/// IEEE binary32 → binary16, round to nearest even (overflow → ±inf, NaN stays NaN).
#[inline]
pub fn f32_to_f16(x: f32) -> u16 {
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xff) as i32;
    let mant = bits & 0x7f_ffff;
    if exp == 0xff {
        return sign | 0x7c00 | if mant != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    if e <= 0 {
        // Subnormal or zero in f16: value = m · 2^-24.
        if e < -10 {
            return sign;
        }
        let m = mant | 0x80_0000; // implicit 1
        let shift = (14 - e) as u32; // 24-bit mantissa → f16 subnormal units
        let half = 1u32 << (shift - 1);
        let rest = m & ((1u32 << shift) - 1);
        let mut r = m >> shift;
        if rest > half || (rest == half && (r & 1) == 1) {
            r += 1;
        }
        return sign | r as u16;
    }
    let mut r = ((e as u32) << 10) | (mant >> 13);
    let rest = mant & 0x1fff;
    if rest > 0x1000 || (rest == 0x1000 && (r & 1) == 1) {
        r += 1; // may carry into the exponent (correct, up to inf)
    }
    sign | r as u16
}
