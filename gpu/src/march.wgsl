// cloudloop-gpu: the GPU ray marcher (compute), the GPU port of cloudloop-preview's
// `march.rs`. Same index-space conventions: voxel (x, y, z) has its centre at (x, y, z), density
// is trilinear between centres and 0 outside the grid (the density textures carry one voxel of
// zeros on every side, so texel v + 1 holds voxel v), the attenuation is trilinear and clamped to
// the edge voxels (an unpadded texture with clamp-to-edge addressing). Step lengths, the
// extinction K and the sun direction are in index units.
//
// A crossfade (--gpu-blend) binds two frames: a and b with the weight w of a. Density is blended
// by eq. 2, the attenuation by eq. 6 (linear) or eq. 5 (exact), the sky visibility S linearly
// (eq. 6 form, as the player), per sample, after the hardware trilinear filter. Without a
// crossfade, b is a and w = 1. A package without a skylight channel binds a 1x1x1 texture of 1
// (S = 1, unshadowed sky light, as the CPU renderer).
//
// The lighting is cloudloop-preview's `shading.rs`, term by term (see `shade_sample`).
//
// The volume channels are the table `CHANNELS` of textures.rs, in its order: channel c has the
// textures `<name>_a` (frame a) and `<name>_b` (frame b) at bindings 4 + 2c and 5 + 2c, and its
// texture value -> physical value factor at `channel_scale(c)` (a unit test checks the
// declarations against the table).

struct Params {
    // Eye in index space (xyz).
    eye: vec4<f32>,
    // World-space camera basis; right and up are scaled to the image-plane half extents.
    forward: vec4<f32>,
    right: vec4<f32>,
    up: vec4<f32>,
    // 1 / voxel size (world -> index).
    inv_vs: vec4<f32>,
    // Grid dims as floats (xyz).
    dims: vec4<f32>,
    // Unit vector toward the sun, index space.
    sun: vec4<f32>,
    // Sun irradiance E_sun.
    sun_color: vec4<f32>,
    // L_sky / 2, zero when the sky term is off.
    half_sky: vec4<f32>,
    sky_top: vec4<f32>,
    sky_horizon: vec4<f32>,
    // Bricks per axis (xyz).
    bdims: vec4<u32>,
    // Texture value -> physical value of channel c at scales[c / 4][c % 4] (q_max * scale for
    // unorm textures; the value of an absent channel's 1x1x1 texture of 1).
    scales: array<vec4<f32>, 2>,
    // Image width, height.
    size: vec2<u32>,
    extinction: f32,
    albedo: f32,
    step: f32,
    exposure: f32,
    // Weight of frame a (1: no crossfade).
    w: f32,
    // 1: eq. 5 (exact) attenuation blend, 0: eq. 6 (linear).
    exact_blend: u32,
    // The two-lobe phase: w HG(g_forward) + (1 - w) HG(g_back).
    g_forward: f32,
    g_back: f32,
    forward_weight: f32,
    // Wrenninge's octaves: k (1: single scattering), a, b, c.
    octaves: u32,
    ms_a: f32,
    ms_b: f32,
    ms_c: f32,
    // 0: ACES fitted (Narkowicz), 1: clamp.
    tone_map: u32,
};

const BRICK: f32 = 8.0;
const MIN_TRANSMITTANCE: f32 = 1e-3;
const PI: f32 = 3.14159265358979;
const MAX_OCTAVES: u32 = 8u;

// Channels of the table CHANNELS (textures.rs).
const DENSITY: u32 = 0u;
const ATTENUATION: u32 = 1u;
const SKY: u32 = 2u;

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var lin: sampler;
@group(0) @binding(2) var<storage, read_write> bricks: array<f32>;
@group(0) @binding(3) var image: texture_storage_2d<rgba8unorm, write>;
@group(0) @binding(4) var density_a: texture_3d<f32>;
@group(0) @binding(5) var density_b: texture_3d<f32>;
@group(0) @binding(6) var atten_a: texture_3d<f32>;
@group(0) @binding(7) var atten_b: texture_3d<f32>;
@group(0) @binding(8) var sky_a: texture_3d<f32>;
@group(0) @binding(9) var sky_b: texture_3d<f32>;

fn channel_scale(c: u32) -> f32 {
    return P.scales[c / 4u][c % 4u];
}

// eq. 2: the crossfaded density w·V_a + (1-w)·V_b.
fn crossfade(w: f32, va: f32, vb: f32) -> f32 {
    return w * va + (1.0 - w) * vb;
}

// eq. 6 read as the linear blend w·L_a + (1-w)·L_b (see cloudloop_player::blend), or, with
// exact_blend, eq. 5: L_a^w · L_b^(1-w).
fn attenuation_blend(w: f32, la: f32, lb: f32) -> f32 {
    if P.exact_blend == 0u || w >= 1.0 {
        return crossfade(w, la, lb);
    }
    if w <= 0.0 {
        return lb;
    }
    if la <= 0.0 || lb <= 0.0 {
        return 0.0;
    }
    return exp2(w * log2(la) + (1.0 - w) * log2(lb));
}

fn density_at(p: vec3<f32>) -> f32 {
    let uv = (p + vec3<f32>(1.5)) / (P.dims.xyz + vec3<f32>(2.0));
    let a = textureSampleLevel(density_a, lin, uv, 0.0).r;
    if P.w >= 1.0 {
        return max(a * channel_scale(DENSITY), 0.0);
    }
    let b = textureSampleLevel(density_b, lin, uv, 0.0).r;
    return max(crossfade(P.w, a, b) * channel_scale(DENSITY), 0.0);
}

// Channel c at p from its unpadded textures of frames a and b (trilinear, clamped to the edge
// voxels), in physical units: (a, b), or (a, a) without a crossfade (w = 1, b not read).
fn sample_clamped(ta: texture_3d<f32>, tb: texture_3d<f32>, c: u32, p: vec3<f32>) -> vec2<f32> {
    let uv = (p + vec3<f32>(0.5)) / P.dims.xyz;
    let a = textureSampleLevel(ta, lin, uv, 0.0).r * channel_scale(c);
    if P.w >= 1.0 {
        return vec2<f32>(a);
    }
    return vec2<f32>(a, textureSampleLevel(tb, lin, uv, 0.0).r * channel_scale(c));
}

// The sun's attenuation L at p, crossfaded by eq. 6 or eq. 5.
fn light_at(p: vec3<f32>) -> f32 {
    let l = sample_clamped(atten_a, atten_b, ATTENUATION, p);
    if P.w >= 1.0 {
        return l.x;
    }
    return attenuation_blend(P.w, l.x, l.y);
}

// Sky visibility S at p, blended linearly (eq. 6 form).
fn sky_visibility_at(p: vec3<f32>) -> f32 {
    let s = sample_clamped(sky_a, sky_b, SKY, p);
    if P.w >= 1.0 {
        return s.x;
    }
    return crossfade(P.w, s.x, s.y);
}

// Henyey–Greenstein phase function (1 - g²) / (4π (1 + g² - 2 g cos θ)^{3/2}), as
// cloudloop_preview::phase_hg.
fn phase_hg(cos_theta: f32, g: f32) -> f32 {
    let denom = max(1.0 + g * g - 2.0 * g * cos_theta, 1e-12);
    return (1.0 - g * g) / (4.0 * PI * denom * sqrt(denom));
}

// The background, as RenderSettings::sky: horizon + (top - horizon) · sqrt(max(d_z, 0)).
fn sky(dir_world: vec3<f32>) -> vec3<f32> {
    let h = sqrt(max(dir_world.z, 0.0));
    return P.sky_horizon.xyz + (P.sky_top.xyz - P.sky_horizon.xyz) * h;
}

// The two-lobe phase w HG(θ, s g_forward) + (1 - w) HG(θ, s g_back), the asymmetries scaled by
// g_scale (the octaves' c^i), as cloudloop_preview::phase_two_lobe.
fn phase_two_lobe(cos_theta: f32, g_scale: f32) -> f32 {
    let w = P.forward_weight;
    return w * phase_hg(cos_theta, g_scale * P.g_forward)
        + (1.0 - w) * phase_hg(cos_theta, g_scale * P.g_back);
}

// What shade_sample needs that is constant along a camera ray, as SampleShading::new:
// E_sun b^i p(θ, c^i g) and a^i per octave (filled by begin_ray).
var<private> octave_sun: array<vec3<f32>, MAX_OCTAVES>;
var<private> octave_exponent: array<f32, MAX_OCTAVES>;
var<private> n_octaves: u32;

fn begin_ray(cos_theta: f32) {
    n_octaves = clamp(P.octaves, 1u, MAX_OCTAVES);
    var ai = 1.0;
    var bi = 1.0;
    var ci = 1.0;
    for (var i = 0u; i < n_octaves; i++) {
        octave_sun[i] = P.sun_color.xyz * (bi * phase_two_lobe(cos_theta, ci));
        octave_exponent[i] = ai;
        ai *= P.ms_a;
        bi *= P.ms_b;
        ci *= P.ms_c;
    }
}

struct Shade {
    color: vec3<f32>,
    trans: f32,
};

// THE lighting model, term by term cloudloop-preview's `shading.rs` (SampleShading::in_scattered)
// inside the sample update of its camera march (`Kernel::pixel`):
//   a = 1 - exp(-K ρ Δ)
//   sun = E_sun Σ_{i<k} b^i p(θ, c^i g) L^{a^i}      (Wrenninge's octaves; k = 1 single scattering)
//   sky = L_sky S / 2                                (uniform sky, isotropic phase; 0 when off)
//   C += T · a · albedo · (sun + sky)
//   T *= 1 - a
// With a = 1/2 the powers L^{a^i} are a chain of square roots (as the CPU computes them).
fn shade_sample(s: Shade, rho: f32, l_in: f32, sv: f32) -> Shade {
    let a = 1.0 - exp(-P.extinction * rho * P.step);
    let l = clamp(l_in, 0.0, 1.0);
    var sun = octave_sun[0] * l;
    if n_octaves > 1u {
        if P.ms_a == 0.5 {
            var p = l;
            for (var i = 1u; i < n_octaves; i++) {
                p = sqrt(p);
                sun += octave_sun[i] * p;
            }
        } else if l > 0.0 {
            let ln_l = log(l);
            for (var i = 1u; i < n_octaves; i++) {
                sun += octave_sun[i] * exp(octave_exponent[i] * ln_l);
            }
        }
    }
    let sky = P.half_sky.xyz * sv;
    var out: Shade;
    out.color = s.color + (sun + sky) * (s.trans * a * P.albedo);
    out.trans = s.trans * (1.0 - a);
    return out;
}

fn safe_inv(v: f32) -> f32 {
    if v == 0.0 {
        return 1e30;
    }
    return 1.0 / v;
}

// grid::ray_box: the slab clip of o + t d, t >= 0, to [lo, hi]; x > y when missed.
fn ray_box(o: vec3<f32>, d: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> vec2<f32> {
    var t0 = 0.0;
    var t1 = 1e30;
    for (var k = 0; k < 3; k++) {
        if abs(d[k]) < 1e-12 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return vec2<f32>(1.0, 0.0);
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let a = (lo[k] - o[k]) * inv;
        let b = (hi[k] - o[k]) * inv;
        t0 = max(t0, min(a, b));
        t1 = min(t1, max(a, b));
        if t0 > t1 {
            return vec2<f32>(1.0, 0.0);
        }
    }
    return vec2<f32>(t0, t1);
}

fn brick_of(p: vec3<f32>) -> vec3<u32> {
    let f = max((p + vec3<f32>(1.0)) / BRICK, vec3<f32>(0.0));
    return min(vec3<u32>(f), P.bdims.xyz - vec3<u32>(1u));
}

fn brick_value(b: vec3<u32>) -> f32 {
    return bricks[b.x + P.bdims.x * (b.y + P.bdims.y * b.z)];
}

// cloudloop_preview::aces_fitted: Narkowicz's ACES fit x (2.51 x + 0.03) / (x (2.43 x + 0.59)
// + 0.14), clamped to [0, 1].
fn aces_fitted(v: f32) -> f32 {
    let x = max(v, 0.0);
    return clamp((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0);
}

// display_to_srgb8: the tone map, then sRGB.
fn display(v: f32) -> f32 {
    if P.tone_map == 0u {
        return linear_to_srgb(aces_fitted(v));
    }
    return linear_to_srgb(v);
}

// linear_to_srgb8 without the final rounding (the rgba8unorm store rounds to nearest).
fn linear_to_srgb(v: f32) -> f32 {
    let c = clamp(v, 0.0, 1.0);
    if c <= 0.0031308 {
        return 12.92 * c;
    }
    return 1.055 * pow(c, 1.0 / 2.4) - 0.055;
}

@compute @workgroup_size(8, 8, 1)
fn march(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= P.size.x || id.y >= P.size.y {
        return;
    }
    let x = 2.0 * (f32(id.x) + 0.5) / f32(P.size.x) - 1.0;
    let y = 1.0 - 2.0 * (f32(id.y) + 0.5) / f32(P.size.y);
    let dir_world = normalize(P.forward.xyz + P.right.xyz * x + P.up.xyz * y);
    let background = sky(dir_world);
    let d = normalize(dir_world * P.inv_vs.xyz);
    let o = P.eye.xyz;
    let span = ray_box(o, d, vec3<f32>(-1.0), P.dims.xyz);
    var s: Shade;
    s.color = vec3<f32>(0.0);
    s.trans = 1.0;
    if span.x <= span.y {
        begin_ray(dot(d, P.sun.xyz));
        let sky_on = any(P.half_sky.xyz != vec3<f32>(0.0));
        let inv_d = vec3<f32>(safe_inv(d.x), safe_inv(d.y), safe_inv(d.z));
        let step = P.step;
        var k = 0.0;
        loop {
            let t = span.x + (k + 0.5) * step;
            if t >= span.y {
                break;
            }
            let p = o + d * t;
            let b = brick_of(p);
            if brick_value(b) <= 0.0 {
                // Empty-space skipping: leave the brick (as the CPU march does).
                var exit = 1e30;
                for (var a = 0; a < 3; a++) {
                    let lo = -1.0 + BRICK * f32(b[a]);
                    if d[a] > 0.0 {
                        exit = min(exit, (lo + BRICK - o[a]) * inv_d[a]);
                    } else if d[a] < 0.0 {
                        exit = min(exit, (lo - o[a]) * inv_d[a]);
                    }
                }
                if exit >= 1e29 {
                    break;
                }
                let next = floor((exit - span.x) / step - 0.5) + 1.0;
                k = select(k + 1.0, next, next > k);
                continue;
            }
            let rho = density_at(p);
            if rho > 0.0 {
                var sv = 0.0;
                if sky_on {
                    sv = sky_visibility_at(p);
                }
                s = shade_sample(s, rho, light_at(p), sv);
                // Early ray termination.
                if s.trans < MIN_TRANSMITTANCE {
                    break;
                }
            }
            k += 1.0;
        }
    }
    let c = (s.color + background * s.trans) * P.exposure;
    let srgb = vec4<f32>(display(c.x), display(c.y), display(c.z), 1.0);
    textureStore(image, vec2<i32>(id.xy), srgb);
}

// The per-brick maximum of the (crossfaded) density, as cloudloop-preview's BrickMap: brick b
// covers voxels 8b - 1 ..= 8b + 7 (clamped to the grid), i.e. texels 8b ..= 8b + 8 of the padded
// texture. One invocation per brick.
@compute @workgroup_size(4, 4, 4)
fn build_bricks(@builtin(global_invocation_id) id: vec3<u32>) {
    if any(id >= P.bdims.xyz) {
        return;
    }
    let last = vec3<i32>(P.dims.xyz);
    let lo = vec3<i32>(id) * 8;
    let hi = min(lo + vec3<i32>(8), last);
    var m = 0.0;
    for (var z = max(lo.z, 1); z <= hi.z; z++) {
        for (var y = max(lo.y, 1); y <= hi.y; y++) {
            for (var x = max(lo.x, 1); x <= hi.x; x++) {
                let c = vec3<i32>(x, y, z);
                let a = textureLoad(density_a, c, 0).r;
                var v = a;
                if P.w < 1.0 {
                    v = crossfade(P.w, a, textureLoad(density_b, c, 0).r);
                }
                m = max(m, v);
            }
        }
    }
    bricks[id.x + P.bdims.x * (id.y + P.bdims.y * id.z)] = m * channel_scale(DENSITY);
}
