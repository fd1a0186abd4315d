//! Height grids for the two terrain tasks: the variable-terrain corridor
//! (regenerated at every reset) and the obstacle arena (boxes rasterised for
//! the observation), plus the heightfield observation window.
//!
//! World frame is MuJoCo's: z up, the robot starts at the origin facing +x.
use rand::Rng;
use rapier3d::prelude::*;

/// Grid spacing (m) of the terrain heights.
pub const CELL: f32 = 0.1;
/// Variable terrain: 110 m along x (6 m flat start behind and around the
/// robot), 40 m across.
pub const VT_LENGTH: f32 = 110.0;
pub const VT_WIDTH: f32 = 40.0;
/// The corridor starts this far behind the robot (the flat start is
/// [-VT_BEHIND, VT_FLAT_START - VT_BEHIND]).
pub const VT_BEHIND: f32 = 3.0;
pub const VT_FLAT_START: f32 = 6.0;
/// Obstacle arena: 100 m × 40 m.
pub const ARENA_LENGTH: f32 = 100.0;
pub const ARENA_WIDTH: f32 = 40.0;
pub const ARENA_BEHIND: f32 = 4.0;
pub const NUM_BOXES: usize = 50;
pub const BOX_HEIGHT: f32 = 4.0;
/// Boxes stay out of this square around the start (half side, m).
pub const START_CLEAR: f32 = 3.0;

/// Heightfield observation: Metamorph's `HfieldObs2D` window (1 m behind,
/// 4 m ahead, 4 m to each side) at `OBS_DIVS` samples per metre, thinned with
/// its inverse-transform rule so it is densest near the torso.
pub const OBS_DIVS: usize = 4;

/// A regular height grid over `[x0, x0 + (nx-1)·CELL] × [y0, y0 + (ny-1)·CELL]`.
#[derive(Clone, Debug)]
pub struct HeightGrid {
    pub x0: f32,
    pub y0: f32,
    pub nx: usize,
    pub ny: usize,
    /// heights[ix * ny + iy]
    pub heights: Vec<f32>,
}

impl HeightGrid {
    pub fn flat(x0: f32, y0: f32, length: f32, width: f32) -> Self {
        let nx = (length / CELL).round() as usize + 1;
        let ny = (width / CELL).round() as usize + 1;
        Self {
            x0,
            y0,
            nx,
            ny,
            heights: vec![0.0; nx * ny],
        }
    }

    pub fn x1(&self) -> f32 {
        self.x0 + (self.nx - 1) as f32 * CELL
    }
    pub fn y1(&self) -> f32 {
        self.y0 + (self.ny - 1) as f32 * CELL
    }

    /// Height of the nearest cell (clamped to the grid), as MuJoCo's
    /// `hfield_idx` lookup in Metamorph.
    pub fn height_at(&self, x: f32, y: f32) -> f32 {
        let ix = (((x - self.x0) / CELL).round().max(0.0) as usize).min(self.nx - 1);
        let iy = (((y - self.y0) / CELL).round().max(0.0) as usize).min(self.ny - 1);
        self.heights[ix * self.ny + iy]
    }

    /// A static rapier heightfield collider covering the grid. parry's
    /// heightfield is y-up with rows along z; rotating +90° about x maps its
    /// y onto our z and its z onto our −y, so row i is y = y1 − i·CELL.
    pub fn collider(&self, friction: f32) -> Collider {
        let (nrows, ncols) = (self.ny, self.nx);
        let mut data = vec![0.0f32; nrows * ncols];
        for j in 0..ncols {
            for i in 0..nrows {
                // flat index i + j * nrows (column-major); row i ↔ iy = ny-1-i
                data[i + j * nrows] = self.heights[j * self.ny + (self.ny - 1 - i)];
            }
        }
        let heights = Array2::new(nrows, ncols, data);
        let scale = Vector::new(self.x1() - self.x0, 1.0, self.y1() - self.y0);
        let centre = Vector::new(
            0.5 * (self.x0 + self.x1()),
            0.5 * (self.y0 + self.y1()),
            0.0,
        );
        ColliderBuilder::heightfield(heights, scale)
            .position(Pose::from_parts(
                centre,
                Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2),
            ))
            .friction(friction)
            .build()
    }
}

/// Metamorph's variable terrain (`envs/modules/terrain.py`, default
/// `cfg.TERRAIN`): a 6 m flat start, then flat pieces alternating with an
/// obstacle drawn uniformly from the three kinds, up to the far end.
/// Metamorph's ranges are half lengths drawn from a discrete grid:
/// - flat pieces of 2, 4 or 6 m (`FLAT_LENGTH_RANGE` [1, 3, 1]);
/// - `curve_slope`: one sine hump `h·sin(π u)` across the corridor, h in
///   0.6, 0.7, …, 1.2 m (`CURVE_HEIGHT_RANGE`), over 8 or 16 m;
/// - `steps`: `NUM_STEPS` 8 units of 0.2 m steps, up three then down three
///   (levels 0, 0.2, 0.4, 0.6, 0.6, 0.4, 0.2, 0: the top is two units long),
///   over 24 or 32 m (`STEP_LENGTH_RANGE` [12, 16, 4]);
/// - `rugged_square`: bands across the corridor 1.0–1.9 m wide (10–19 cells
///   of 0.1 m), each a triangle wave along x from 0 to 2 with 5 or 7.5
///   periods over the segment, clipped at 0.2 or 0.3 m
///   (`RUGGED_SQUARE_CLIP_RANGE`): plateaus with narrow grooves, over 8 or 16 m.
pub fn variable_terrain<R: Rng>(rng: &mut R) -> HeightGrid {
    let mut g = HeightGrid::flat(-VT_BEHIND, -VT_WIDTH / 2.0, VT_LENGTH, VT_WIDTH);
    let end = g.x1();
    let mut x = g.x0 + VT_FLAT_START;
    loop {
        x += [2.0f32, 4.0, 6.0][rng.gen_range(0..3)];
        let kind = rng.gen_range(0..3);
        let len = match kind {
            0 | 2 => [8.0f32, 16.0][rng.gen_range(0..2)],
            _ => [24.0f32, 32.0][rng.gen_range(0..2)],
        };
        if x + len > end - 1.0 {
            break;
        }
        let (x_start, ny) = (x, g.ny);
        let ix0 = ((x_start - g.x0) / CELL).ceil() as usize;
        let ix1 = (((x_start + len) - g.x0) / CELL).floor() as usize;
        let cols = ix0..=ix1.min(g.nx - 1);
        // position of column ix inside the segment, in [0, 1]
        let u_of = |ix: usize| ((g.x0 + ix as f32 * CELL - x_start) / len).clamp(0.0, 1.0);
        match kind {
            0 => {
                let h = 0.1 * rng.gen_range(6..=12) as f32;
                for ix in cols {
                    let z = (h * (std::f32::consts::PI * u_of(ix)).sin()).max(0.0);
                    g.heights[ix * ny..(ix + 1) * ny].fill(z);
                }
            }
            1 => {
                const LEVELS: [f32; 8] = [0.0, 0.2, 0.4, 0.6, 0.6, 0.4, 0.2, 0.0];
                for ix in cols {
                    let k = ((u_of(ix) * 8.0).floor() as usize).min(7);
                    g.heights[ix * ny..(ix + 1) * ny].fill(LEVELS[k]);
                }
            }
            _ => {
                let mut iy = 0;
                while iy < ny {
                    let width = rng.gen_range(10..20usize);
                    let half_periods = [10.0f32, 15.0][rng.gen_range(0..2)];
                    let clip = [0.2f32, 0.3][rng.gen_range(0..2)];
                    for ix in cols.clone() {
                        // scipy's sawtooth(t, 0.5) + 1 over t in [0, half_periods·π]
                        let t = u_of(ix) * half_periods / 2.0;
                        let p = t.rem_euclid(1.0);
                        let z = (2.0 - (4.0 * p - 2.0).abs()).min(clip);
                        for y in iy..(iy + width).min(ny) {
                            g.heights[ix * ny + y] = z;
                        }
                    }
                    iy += width;
                }
            }
        }
        x += len;
    }
    g
}

/// An axis-aligned box obstacle (centre, half extents in x and y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArenaBox {
    pub cx: f32,
    pub cy: f32,
    pub hx: f32,
    pub hy: f32,
}

/// Metamorph's obstacle arena: 50 boxes with sides 1–2 m in 0.2 m steps,
/// placed without overlap, inside the walls and clear of the start square.
pub fn arena_boxes<R: Rng>(rng: &mut R) -> Vec<ArenaBox> {
    let (x0, x1) = (-ARENA_BEHIND, ARENA_LENGTH - ARENA_BEHIND);
    let (y0, y1) = (-ARENA_WIDTH / 2.0, ARENA_WIDTH / 2.0);
    let mut boxes: Vec<ArenaBox> = Vec::with_capacity(NUM_BOXES);
    let mut tries = 0;
    while boxes.len() < NUM_BOXES && tries < 100_000 {
        tries += 1;
        let side = |rng: &mut R| 1.0 + 0.2 * rng.gen_range(0..=5) as f32;
        let (sx, sy) = (side(rng), side(rng));
        let b = ArenaBox {
            cx: rng.gen_range(x0 + sx / 2.0 + 0.5..x1 - sx / 2.0 - 0.5),
            cy: rng.gen_range(y0 + sy / 2.0 + 1.0..y1 - sy / 2.0 - 1.0),
            hx: sx / 2.0,
            hy: sy / 2.0,
        };
        let clear_of_start = (b.cx.abs() - b.hx) > START_CLEAR || (b.cy.abs() - b.hy) > START_CLEAR;
        let overlaps = boxes
            .iter()
            .any(|o| (o.cx - b.cx).abs() < o.hx + b.hx && (o.cy - b.cy).abs() < o.hy + b.hy);
        if clear_of_start && !overlaps {
            boxes.push(b);
        }
    }
    boxes
}

/// The arena's heights for the observation: 0 on the floor, BOX_HEIGHT on
/// boxes and walls (the grid's border row/column).
pub fn arena_grid(boxes: &[ArenaBox]) -> HeightGrid {
    let mut g = HeightGrid::flat(-ARENA_BEHIND, -ARENA_WIDTH / 2.0, ARENA_LENGTH, ARENA_WIDTH);
    let ny = g.ny;
    for b in boxes {
        let ix0 = (((b.cx - b.hx) - g.x0) / CELL).round().max(0.0) as usize;
        let ix1 = ((((b.cx + b.hx) - g.x0) / CELL).round() as usize).min(g.nx - 1);
        let iy0 = (((b.cy - b.hy) - g.y0) / CELL).round().max(0.0) as usize;
        let iy1 = ((((b.cy + b.hy) - g.y0) / CELL).round() as usize).min(ny - 1);
        for ix in ix0..=ix1 {
            for iy in iy0..=iy1 {
                g.heights[ix * ny + iy] = BOX_HEIGHT;
            }
        }
    }
    for ix in 0..g.nx {
        g.heights[ix * ny] = BOX_HEIGHT;
        g.heights[ix * ny + ny - 1] = BOX_HEIGHT;
    }
    for iy in 0..ny {
        g.heights[iy] = BOX_HEIGHT;
        g.heights[(g.nx - 1) * ny + iy] = BOX_HEIGHT;
    }
    g
}

/// Static colliders of the arena: floor, four walls and the boxes.
pub fn arena_colliders(boxes: &[ArenaBox], friction: f32) -> Vec<Collider> {
    let (x0, x1) = (-ARENA_BEHIND, ARENA_LENGTH - ARENA_BEHIND);
    let (cx, hx, hy) = (0.5 * (x0 + x1), 0.5 * ARENA_LENGTH, 0.5 * ARENA_WIDTH);
    let hz = 0.5 * BOX_HEIGHT;
    let t = 0.25;
    let mut out = vec![
        ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z))
            .friction(friction)
            .build(),
    ];
    let walls = [
        (cx, hy + t, hx + 2.0 * t, t),
        (cx, -hy - t, hx + 2.0 * t, t),
        (x0 - t, 0.0, t, hy),
        (x1 + t, 0.0, t, hy),
    ];
    for (x, y, ex, ey) in walls {
        out.push(
            ColliderBuilder::cuboid(ex, ey, hz)
                .translation(Vector::new(x, y, hz))
                .friction(friction)
                .build(),
        );
    }
    for b in boxes {
        out.push(
            ColliderBuilder::cuboid(b.hx, b.hy, hz)
                .translation(Vector::new(b.cx, b.cy, hz))
                .friction(friction)
                .build(),
        );
    }
    out
}

/// Metamorph's `_sample_non_uniform`: integer offsets 0..end, densest near 0.
fn sample_non_uniform(end: usize) -> Vec<i32> {
    let n = end as f64;
    let raw: Vec<f64> = (0..end).map(|i| -(1.0 - i as f64 / n).ln()).collect();
    let last = raw[end - 1];
    let mut pts: Vec<i32> = raw.iter().map(|p| (p / last * n) as i32).collect();
    pts.dedup();
    pts
}

fn sample_non_uniform_range(low: usize, hi: usize) -> Vec<i32> {
    let mut pts: Vec<i32> = sample_non_uniform(low).iter().map(|p| -p).collect();
    pts.extend(sample_non_uniform(hi));
    pts.sort_unstable();
    pts.dedup();
    pts
}

/// The fixed sample offsets (metres, torso heading frame: x ahead, y left)
/// of the heightfield observation, x fastest.
pub fn hfield_offsets() -> Vec<(f32, f32)> {
    let d = OBS_DIVS;
    let xs = sample_non_uniform_range(d, 4 * d);
    let ys = sample_non_uniform_range(4 * d, 4 * d);
    let mut out = Vec::with_capacity(xs.len() * ys.len());
    for &y in &ys {
        for &x in &xs {
            out.push((x as f32 / d as f32, y as f32 / d as f32));
        }
    }
    out
}

/// Heights at the offsets, rotated by the torso's heading `yaw`, minus the
/// height of the torso's own cell.
pub fn hfield_obs(
    g: &HeightGrid,
    offsets: &[(f32, f32)],
    x: f32,
    y: f32,
    yaw: f32,
    out: &mut [f32],
) {
    let (s, c) = yaw.sin_cos();
    let h0 = g.height_at(x, y);
    for (o, &(dx, dy)) in out.iter_mut().zip(offsets) {
        let wx = x + c * dx - s * dy;
        let wy = y + s * dx + c * dy;
        *o = g.height_at(wx, wy) - h0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn offsets_follow_metamorphs_rule() {
        // numpy's values for divs = 4 (behind 4, front 16, sides 16 cells).
        assert_eq!(
            sample_non_uniform_range(4, 16),
            vec![-4, -2, 0, 1, 2, 3, 4, 5, 6, 8, 9, 12, 16]
        );
        assert_eq!(sample_non_uniform_range(16, 16).len(), 21);
        assert_eq!(hfield_offsets().len(), 273);
    }

    #[test]
    fn variable_terrain_has_a_flat_start_and_obstacles() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let g = variable_terrain(&mut rng);
        for x in [-2.9f32, 0.0, 2.9] {
            assert_eq!(g.height_at(x, 0.0), 0.0);
        }
        let max = g.heights.iter().cloned().fold(0.0f32, f32::max);
        assert!(max > 0.19 && max <= 1.2001, "max height {max}");
        let g2 = variable_terrain(&mut rng);
        assert_ne!(g.heights, g2.heights, "regenerated terrain must differ");
    }

    #[test]
    fn variable_terrain_profiles_are_metamorphs() {
        // Over many corridors: every height is a hill (≤ 1.2 m), a step level
        // (a multiple of 0.2 up to 0.6) or a rugged value (≤ 0.3); steps
        // reach 0.6 m, never more; rugged bands sit mostly on their clip level.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut saw_top_step, mut plateau, mut rugged) = (false, 0usize, 0usize);
        for _ in 0..20 {
            let g = variable_terrain(&mut rng);
            for ix in 0..g.nx {
                let col = &g.heights[ix * g.ny..(ix + 1) * g.ny];
                assert!(col.iter().all(|&h| (0.0..=1.2001).contains(&h)));
                let varies = col.iter().any(|&h| (h - col[0]).abs() > 1e-6);
                if varies {
                    // only rugged squares vary across the corridor
                    for &h in col {
                        assert!(h <= 0.3001, "rugged height {h}");
                        rugged += 1;
                        if (h - 0.2).abs() < 1e-6 || (h - 0.3).abs() < 1e-6 {
                            plateau += 1;
                        }
                    }
                } else if (col[0] - 0.6).abs() < 1e-6 {
                    saw_top_step = true;
                }
            }
        }
        assert!(saw_top_step, "no 0.6 m step top seen");
        assert!(rugged > 0, "no rugged square seen");
        assert!(
            plateau as f64 > 0.7 * rugged as f64,
            "rugged squares: {plateau} of {rugged} cells on the clip level"
        );
    }

    #[test]
    fn boxes_do_not_overlap_and_clear_the_start() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let b = arena_boxes(&mut rng);
        assert_eq!(b.len(), NUM_BOXES);
        for (i, p) in b.iter().enumerate() {
            assert!((1.0..=2.0001).contains(&(2.0 * p.hx)));
            assert!(p.cx.abs() - p.hx > START_CLEAR || p.cy.abs() - p.hy > START_CLEAR);
            for q in &b[i + 1..] {
                assert!(!((p.cx - q.cx).abs() < p.hx + q.hx && (p.cy - q.cy).abs() < p.hy + q.hy));
            }
        }
    }

    #[test]
    fn hfield_obs_rotates_with_heading() {
        let mut g = HeightGrid::flat(-5.0, -5.0, 10.0, 10.0);
        // a 1 m step for x > 2
        for ix in 0..g.nx {
            if g.x0 + ix as f32 * CELL > 2.0 {
                for iy in 0..g.ny {
                    g.heights[ix * g.ny + iy] = 1.0;
                }
            }
        }
        let offs = vec![(3.0, 0.0), (0.0, 3.0)];
        let mut out = vec![0.0; 2];
        hfield_obs(&g, &offs, 0.0, 0.0, 0.0, &mut out);
        assert_eq!(out, vec![1.0, 0.0]);
        // facing +y: "ahead" is +y (flat), "left" is −x (flat)
        hfield_obs(&g, &offs, 0.0, 0.0, std::f32::consts::FRAC_PI_2, &mut out);
        assert_eq!(out, vec![0.0, 0.0]);
        // facing −y: left is +x → the step
        hfield_obs(&g, &offs, 0.0, 0.0, -std::f32::consts::FRAC_PI_2, &mut out);
        assert_eq!(out, vec![0.0, 1.0]);
    }
}
