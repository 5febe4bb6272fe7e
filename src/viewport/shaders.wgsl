// Viewport shaders, drawn inside egui's render pass. Lighting is computed in linear RGB and
// gamma-encoded at the end when egui's target is not sRGB (g.output.x = 1). Depth is standard
// 0..1 Z (0 = near), cleared to 1 by egui.

struct Globals {
    view_proj: mat4x4<f32>,
    inv_view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light_dir: vec4<f32>,
    // x: fade radius, y: minor grid spacing, zw: camera target xz
    grid: vec4<f32>,
    output: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;

fn encode(c: vec3<f32>) -> vec3<f32> {
    if (g.output.x > 0.5) {
        // sRGB encoding without pow (costly in a software renderer): a fit of 1.055 c^(1/2.4) − 0.055
        // by square roots, within 0.003 over [0, 1], linear below 0.0031308 as the standard.
        let x = max(c, vec3<f32>(0.0));
        let s1 = sqrt(x);
        let s2 = sqrt(s1);
        let s3 = sqrt(s2);
        let hi = 0.585122381 * s1 + 0.783140355 * s2 - 0.368262736 * s3;
        return select(hi, x * 12.92, x <= vec3<f32>(0.0031308));
    }
    return c;
}

const SKY_TOP: vec3<f32> = vec3<f32>(0.030, 0.036, 0.048);
const HORIZON: vec3<f32> = vec3<f32>(0.070, 0.075, 0.085);
const GROUND: vec3<f32> = vec3<f32>(0.038, 0.040, 0.045);

// ---------------------------------------------------------------- background: sky, then the ground
// The sky is a screen triangle behind everything; the ground is real geometry (a quad the size of
// the grid's fade radius), so its depth comes from the rasterizer: a per-pixel ray cast writing
// frag_depth cost a software renderer more than the whole skeleton.

struct SkyOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) color: vec3<f32>,
};

@vertex
fn vs_sky(@builtin(vertex_index) i: u32) -> SkyOut {
    // Two triangles covering the screen, on the far plane, coloured per corner by the elevation of
    // the view ray there: the orbit camera never rolls, so the gradient runs top to bottom and the
    // fragment shader only passes the colour on (a per-pixel gradient cost ~4 ms in lavapipe).
    let corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let xy = corners[i];
    let near_h = g.inv_view_proj * vec4<f32>(xy, 0.0, 1.0);
    let far_h = g.inv_view_proj * vec4<f32>(xy, 0.9999, 1.0);
    let dir = normalize(far_h.xyz / far_h.w - near_h.xyz / near_h.w);
    var o: SkyOut;
    o.pos = vec4<f32>(xy, 1.0, 1.0);
    o.color = encode(mix(HORIZON, SKY_TOP, sqrt(clamp(dir.y, 0.0, 1.0))));
    return o;
}

@fragment
fn fs_sky(in: SkyOut) -> @location(0) vec4<f32> {
    return vec4<f32>(in.color, 1.0);
}

struct GroundOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) world: vec3<f32>,
};

@vertex
fn vs_ground(@builtin(vertex_index) i: u32) -> GroundOut {
    // Two triangles: a square of half-size = fade radius around the camera target.
    let corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let c = g.grid.zw + corners[i] * g.grid.x;
    var o: GroundOut;
    o.world = vec3<f32>(c.x, 0.0, c.y);
    o.pos = g.view_proj * vec4<f32>(o.world, 1.0);
    return o;
}

fn grid_lines(p: vec2<f32>, spacing: f32) -> f32 {
    let c = p / spacing;
    let w = fwidth(c);
    let d = abs(fract(c - 0.5) - 0.5) / max(w, vec2<f32>(1e-6));
    let line = 1.0 - min(min(d.x, d.y), 1.0);
    // Fade a level out before its lines get closer than ~3 px, instead of moiré.
    let lod = 1.0 - smoothstep(0.15, 0.35, max(w.x, w.y));
    return line * lod;
}

fn axis_line(v: f32) -> f32 {
    let w = max(fwidth(v), 1e-6);
    return 1.0 - clamp(abs(v) / (1.5 * w), 0.0, 1.0);
}

@fragment
fn fs_ground(in: GroundOut) -> @location(0) vec4<f32> {
    let xz = in.world.xz;
    let s = g.grid.y;
    let minor = grid_lines(xz, s);
    let major = grid_lines(xz, s * 10.0);
    let ax_x = axis_line(xz.y); // the X axis is the line z = 0
    let ax_z = axis_line(xz.x);
    let dist = length(xz - g.grid.zw);
    let fade = 1.0 - smoothstep(0.25 * g.grid.x, g.grid.x, dist);
    var c = GROUND;
    c = mix(c, vec3<f32>(0.09, 0.095, 0.105), minor * 0.6);
    c = mix(c, vec3<f32>(0.22, 0.23, 0.25), major * 0.8);
    c = mix(c, vec3<f32>(0.75, 0.16, 0.14), ax_x);
    c = mix(c, vec3<f32>(0.16, 0.30, 0.80), ax_z);
    // Grazing angles fade into the horizon haze too.
    let to_eye = g.eye.xyz - in.world;
    let graze = smoothstep(0.0, 0.12, abs(to_eye.y) * inverseSqrt(dot(to_eye, to_eye)));
    return vec4<f32>(encode(mix(HORIZON, c, fade * graze)), 1.0);
}

// ---------------------------------------------------------------- ground overlays

struct OvIn {
    @location(0) pos: vec3<f32>,
    @location(1) kind: f32,
    @location(2) uv: vec2<f32>,
    @location(3) color: vec4<f32>,
};

struct OvOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) color: vec4<f32>,
    @location(2) kind: f32,
};

@vertex
fn vs_overlay(v: OvIn) -> OvOut {
    var o: OvOut;
    o.pos = g.view_proj * vec4<f32>(v.pos, 1.0);
    o.uv = v.uv;
    o.color = v.color;
    o.kind = v.kind;
    return o;
}

@fragment
fn fs_overlay(in: OvOut) -> @location(0) vec4<f32> {
    let r = length(in.uv);
    var a = in.color.a;
    if (in.kind > 1.5) {
        // Disc with a bright rim, antialiased.
        let w = fwidth(r) * 1.5;
        a = a * (1.0 - smoothstep(1.0 - w, 1.0, r)) * (0.55 + 0.45 * smoothstep(0.55, 0.75, r));
    } else if (in.kind > 0.5) {
        let f = clamp(1.0 - r * r, 0.0, 1.0);
        a = a * f * f;
    }
    return vec4<f32>(encode(in.color.rgb) * a, a);
}

// ---------------------------------------------------------------- bones and joints

struct CapIn {
    @location(0) dir: vec3<f32>,
    @location(1) t: f32,
    @location(2) m0: vec4<f32>,
    @location(3) m1: vec4<f32>,
    @location(4) m2: vec4<f32>,
    @location(5) m3: vec4<f32>,
    @location(6) radii: vec4<f32>,
    @location(7) color: vec4<f32>,
};

struct CapOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) world: vec3<f32>,
    @location(2) color: vec4<f32>,
};

@vertex
fn vs_capsule(v: CapIn) -> CapOut {
    let u = v.m0.xyz;
    let bone = v.m1.xyz;
    let w = v.m2.xyz;
    let a = v.m3.xyz;
    let axis = cross(u, w);
    let r = mix(v.radii.x, v.radii.y, v.t);
    let n = u * v.dir.x + axis * v.dir.y + w * v.dir.z;
    let p = a + bone * v.t + n * r;
    var o: CapOut;
    o.pos = g.view_proj * vec4<f32>(p, 1.0);
    o.normal = n;
    o.world = p;
    o.color = v.color;
    return o;
}

@fragment
fn fs_capsule(in: CapOut) -> @location(0) vec4<f32> {
    let n = normalize(in.normal);
    let l = g.light_dir.xyz;
    let v = normalize(g.eye.xyz - in.world);
    let h = normalize(l + v);
    let albedo = in.color.rgb;
    let diffuse = max(dot(n, l), 0.0);
    // Hemisphere ambient: cool sky from above, dim warm bounce from the floor.
    let hemi = mix(vec3<f32>(0.05, 0.045, 0.04), vec3<f32>(0.30, 0.33, 0.38), n.y * 0.5 + 0.5);
    let spec = pow(max(dot(n, h), 0.0), 48.0) * 0.25;
    let rim = pow(1.0 - max(dot(n, v), 0.0), 3.0) * 0.12;
    // A little darker near the floor: cheap contact occlusion that grounds the feet.
    let ao = mix(0.6, 1.0, clamp(in.world.y / 25.0, 0.0, 1.0));
    let c = albedo * (hemi * ao + vec3<f32>(1.0, 0.97, 0.92) * diffuse * 0.95) + vec3<f32>(spec + rim);
    return vec4<f32>(encode(c) * in.color.a, in.color.a);
}
