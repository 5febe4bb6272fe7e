//! wgpu side of the viewport: pipelines and the egui paint callback.
//!
//! The scene is drawn straight into egui's render pass (no offscreen target, no composite): on a
//! software rasterizer (lavapipe) a full-screen composite and a second MSAA clear/resolve cost
//! more than the whole scene, and on a GPU drawing in place is free. So the pipelines must match
//! egui's pass exactly: its colour format, its MSAA sample count and its depth format, which the
//! app sets through `eframe::NativeOptions` ([`super::PassConfig`]). egui clears that depth
//! buffer to 1 and never writes it, so depth is standard (not reversed) Z with `Less` tests.
//!
//! Buffers are written in `prepare`; `paint` issues at most four draw calls: background (sky +
//! grid, one full-screen triangle), ground overlays (shadows, trajectory, contacts), opaque
//! capsules (all bones and joints of every opaque skeleton, instanced) and ghost capsules (same
//! instance buffer, blended).

use super::geometry::{self, CapsuleInstance, CapsuleVertex, Globals, OverlayVertex};
use eframe::egui_wgpu::{self, wgpu};
use std::sync::Arc;

/// Pipelines and the unit mesh: created once per device.
pub struct Gpu {
    pub sample_count: u32,
    /// The target is not sRGB, so shaders gamma-encode their linear result.
    pub encode_srgb: bool,
    layout: wgpu::BindGroupLayout,
    sky: wgpu::RenderPipeline,
    ground: wgpu::RenderPipeline,
    overlay: wgpu::RenderPipeline,
    capsule_opaque: wgpu::RenderPipeline,
    capsule_ghost: wgpu::RenderPipeline,
    mesh_vertices: wgpu::Buffer,
    mesh_indices: wgpu::Buffer,
    mesh_index_count: u32,
    /// The ghosts' coarser capsule, after the full one in the same buffers: (first index, index
    /// count, base vertex). Ghosts are faint and many; a software renderer pays per triangle.
    ghost_mesh: (u32, u32, i32),
}

fn buffer_with(
    device: &wgpu::Device,
    label: &str,
    bytes: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytes,
        usage,
    })
}

const PREMULTIPLIED: wgpu::BlendState = wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING;

impl Gpu {
    pub fn new(
        device: &wgpu::Device,
        color_format: wgpu::TextureFormat,
        sample_count: u32,
        depth_format: wgpu::TextureFormat,
    ) -> Gpu {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("viewport shaders"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shaders.wgsl").into()),
        });
        let layout = globals_layout(device);
        let pipelines = PipelineFactory {
            device,
            layout: device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("viewport"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            }),
            module,
            color_format,
            sample_count,
            depth_format,
        };
        let (sky, ground) = pipelines.background();
        let overlay = pipelines.overlay();
        let (capsule_opaque, capsule_ghost) = pipelines.capsules();
        let mesh = CapsuleMeshes::new(device);
        Gpu {
            sample_count,
            encode_srgb: !color_format.is_srgb(),
            layout,
            sky,
            ground,
            overlay,
            capsule_opaque,
            capsule_ghost,
            mesh_vertices: mesh.vertices,
            mesh_indices: mesh.indices,
            mesh_index_count: mesh.index_count,
            ghost_mesh: mesh.ghost,
        }
    }
}

/// One uniform buffer of [`Globals`], read by every stage of every pipeline.
fn globals_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("viewport globals"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<Globals>() as u64),
            },
            count: None,
        }],
    })
}

/// What tells the viewport's pipelines apart; everything else is shared.
struct PipelineSpec<'a> {
    label: &'a str,
    vs: &'a str,
    fs: &'a str,
    buffers: &'a [Option<wgpu::VertexBufferLayout<'a>>],
    blend: Option<wgpu::BlendState>,
    depth_write: bool,
    compare: wgpu::CompareFunction,
    cull: Option<wgpu::Face>,
}

/// What all the pipelines share: one shader module and layout, and egui's pass formats (see the
/// module doc: they must match the pass we draw into).
struct PipelineFactory<'a> {
    device: &'a wgpu::Device,
    layout: wgpu::PipelineLayout,
    module: wgpu::ShaderModule,
    color_format: wgpu::TextureFormat,
    sample_count: u32,
    depth_format: wgpu::TextureFormat,
}

impl PipelineFactory<'_> {
    fn make(&self, spec: PipelineSpec) -> wgpu::RenderPipeline {
        self.device
            .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(spec.label),
                layout: Some(&self.layout),
                vertex: wgpu::VertexState {
                    module: &self.module,
                    entry_point: Some(spec.vs),
                    buffers: spec.buffers,
                    compilation_options: Default::default(),
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    cull_mode: spec.cull,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: self.depth_format,
                    depth_write_enabled: Some(spec.depth_write),
                    depth_compare: Some(spec.compare),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState {
                    count: self.sample_count,
                    mask: !0,
                    alpha_to_coverage_enabled: false,
                },
                fragment: Some(wgpu::FragmentState {
                    module: &self.module,
                    entry_point: Some(spec.fs),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: self.color_format,
                        blend: spec.blend,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                    compilation_options: Default::default(),
                }),
                multiview_mask: None,
                cache: None,
            })
    }

    /// Sky and ground grid: full-screen triangles with no vertex buffers. The sky ignores depth;
    /// the ground writes it so the overlays and capsules sort against the floor.
    fn background(&self) -> (wgpu::RenderPipeline, wgpu::RenderPipeline) {
        use wgpu::CompareFunction::{Always, LessEqual};
        let sky = self.make(PipelineSpec {
            label: "viewport sky",
            vs: "vs_sky",
            fs: "fs_sky",
            buffers: &[],
            blend: None,
            depth_write: false,
            compare: Always,
            cull: None,
        });
        let ground = self.make(PipelineSpec {
            label: "viewport ground",
            vs: "vs_ground",
            fs: "fs_ground",
            buffers: &[],
            blend: None,
            depth_write: true,
            compare: LessEqual,
            cull: None,
        });
        (sky, ground)
    }

    /// Shadows, trajectory and contacts: blended on the ground, writing no depth.
    fn overlay(&self) -> wgpu::RenderPipeline {
        let overlay_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<OverlayVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32, 2 => Float32x2, 3 => Float32x4],
        };
        self.make(PipelineSpec {
            label: "viewport overlay",
            vs: "vs_overlay",
            fs: "fs_overlay",
            buffers: &[Some(overlay_layout)],
            blend: Some(PREMULTIPLIED),
            depth_write: false,
            compare: wgpu::CompareFunction::LessEqual,
            cull: None,
        })
    }

    /// Opaque and ghost capsules: the unit mesh per vertex, one [`CapsuleInstance`] per bone or
    /// joint.
    fn capsules(&self) -> (wgpu::RenderPipeline, wgpu::RenderPipeline) {
        use wgpu::CompareFunction::Less;
        let capsule_buffers = [
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<CapsuleVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32],
            }),
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<CapsuleInstance>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4, 6 => Float32x4, 7 => Float32x4],
            }),
        ];
        let back = Some(wgpu::Face::Back);
        let opaque = self.make(PipelineSpec {
            label: "viewport bones",
            vs: "vs_capsule",
            fs: "fs_capsule",
            buffers: &capsule_buffers,
            blend: None,
            depth_write: true,
            compare: Less,
            cull: back,
        });
        // Ghosts write depth too: each ghost then shows only its nearest surface, not a muddle of
        // every overlapping bone end.
        let ghost = self.make(PipelineSpec {
            label: "viewport ghosts",
            vs: "vs_capsule",
            fs: "fs_capsule",
            buffers: &capsule_buffers,
            blend: Some(PREMULTIPLIED),
            depth_write: true,
            compare: Less,
            cull: back,
        });
        (opaque, ghost)
    }
}

/// The full capsule and the ghosts' coarser one in one vertex and one index buffer, so both draw
/// from the same bindings.
struct CapsuleMeshes {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    /// (first index, index count, base vertex) of the ghost capsule.
    ghost: (u32, u32, i32),
}

impl CapsuleMeshes {
    fn new(device: &wgpu::Device) -> CapsuleMeshes {
        let (mut verts, mut idx) = geometry::capsule_mesh(10, 3);
        let (ghost_verts, ghost_idx) = geometry::capsule_mesh(6, 2);
        let ghost = (idx.len() as u32, ghost_idx.len() as u32, verts.len() as i32);
        let index_count = idx.len() as u32;
        verts.extend(ghost_verts);
        idx.extend(ghost_idx);
        CapsuleMeshes {
            vertices: buffer_with(
                device,
                "capsule vertices",
                bytemuck::cast_slice(&verts),
                wgpu::BufferUsages::VERTEX,
            ),
            indices: buffer_with(
                device,
                "capsule indices",
                bytemuck::cast_slice(&idx),
                wgpu::BufferUsages::INDEX,
            ),
            index_count,
            ghost,
        }
    }
}

/// Per-viewport GPU buffers, grown on demand (never shrunk: a scene's size hardly changes).
#[derive(Clone)]
pub struct Buffers {
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    instances: wgpu::Buffer,
    overlay: wgpu::Buffer,
}

fn grow(
    device: &wgpu::Device,
    buf: &mut wgpu::Buffer,
    needed: u64,
    usage: wgpu::BufferUsages,
    label: &str,
) {
    if buf.size() < needed {
        *buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: needed.next_power_of_two(),
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
    }
}

impl Buffers {
    pub fn new(device: &wgpu::Device, gpu: &Gpu) -> Buffers {
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("viewport globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("viewport globals"),
            layout: &gpu.layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: globals.as_entire_binding(),
            }],
        });
        let mut b = Buffers {
            globals,
            bind_group,
            instances: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("viewport instances"),
                size: 0,
                usage: wgpu::BufferUsages::VERTEX,
                mapped_at_creation: false,
            }),
            overlay: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("viewport overlay"),
                size: 0,
                usage: wgpu::BufferUsages::VERTEX,
                mapped_at_creation: false,
            }),
        };
        b.reserve(device, 1024, 4096);
        b
    }

    /// Make room for `instances` capsules and `overlay` overlay vertices.
    pub fn reserve(&mut self, device: &wgpu::Device, instances: usize, overlay: usize) {
        let v = wgpu::BufferUsages::VERTEX;
        grow(
            device,
            &mut self.instances,
            (instances * std::mem::size_of::<CapsuleInstance>()) as u64,
            v,
            "viewport instances",
        );
        grow(
            device,
            &mut self.overlay,
            (overlay * std::mem::size_of::<OverlayVertex>()) as u64,
            v,
            "viewport overlay",
        );
    }
}

/// Everything one frame needs; handed to egui as a paint callback.
pub struct FrameCallback {
    pub gpu: Arc<Gpu>,
    pub buffers: Buffers,
    pub globals: Globals,
    pub capsules: Vec<CapsuleInstance>,
    pub opaque: u32,
    pub overlay: Vec<OverlayVertex>,
    /// Draw the sky and ground grid (off only to measure the rest).
    pub background: bool,
}

impl FrameCallback {
    /// Everything to draw `scene` seen by `camera` at `aspect` (buffers grown as needed): the
    /// widget and the offscreen benchmark build frames the same way.
    pub(super) fn build(
        gpu: &Arc<Gpu>,
        buffers: &mut Buffers,
        device: &wgpu::Device,
        scene: &super::Scene,
        camera: &super::OrbitCamera,
        aspect: f32,
    ) -> FrameCallback {
        let (capsules, opaque) = geometry::capsule_instances(scene);
        let overlay = geometry::overlay_vertices(scene);
        buffers.reserve(device, capsules.len(), overlay.len());
        let mut globals = geometry::globals(camera, aspect);
        globals.output[0] = f32::from(u8::from(gpu.encode_srgb));
        FrameCallback {
            gpu: gpu.clone(),
            buffers: buffers.clone(),
            globals,
            capsules,
            opaque,
            overlay,
            background: true,
        }
    }

    pub(super) fn upload(&self, queue: &wgpu::Queue) {
        queue.write_buffer(&self.buffers.globals, 0, bytemuck::bytes_of(&self.globals));
        if !self.capsules.is_empty() {
            queue.write_buffer(
                &self.buffers.instances,
                0,
                bytemuck::cast_slice(&self.capsules),
            );
        }
        if !self.overlay.is_empty() {
            queue.write_buffer(
                &self.buffers.overlay,
                0,
                bytemuck::cast_slice(&self.overlay),
            );
        }
    }

    /// Draw into egui's pass; egui has already set the viewport and scissor to our rect.
    pub(super) fn draw(&self, pass: &mut wgpu::RenderPass<'static>) {
        let g = &self.gpu;
        pass.set_bind_group(0, &self.buffers.bind_group, &[]);
        if self.background {
            pass.set_pipeline(&g.sky);
            pass.draw(0..6, 0..1);
            pass.set_pipeline(&g.ground);
            pass.draw(0..6, 0..1);
        }
        if !self.overlay.is_empty() {
            pass.set_pipeline(&g.overlay);
            pass.set_vertex_buffer(0, self.buffers.overlay.slice(..));
            pass.draw(0..self.overlay.len() as u32, 0..1);
        }
        let n = self.capsules.len() as u32;
        if n > 0 {
            pass.set_vertex_buffer(0, g.mesh_vertices.slice(..));
            pass.set_vertex_buffer(1, self.buffers.instances.slice(..));
            pass.set_index_buffer(g.mesh_indices.slice(..), wgpu::IndexFormat::Uint16);
            if self.opaque > 0 {
                pass.set_pipeline(&g.capsule_opaque);
                pass.draw_indexed(0..g.mesh_index_count, 0, 0..self.opaque);
            }
            if n > self.opaque {
                pass.set_pipeline(&g.capsule_ghost);
                let (first, count, base) = g.ghost_mesh;
                pass.draw_indexed(first..first + count, base, self.opaque..n);
            }
        }
    }
}

impl egui_wgpu::CallbackTrait for FrameCallback {
    fn prepare(
        &self,
        _device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        _resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        self.upload(queue);
        Vec::new()
    }

    fn paint(
        &self,
        _info: eframe::egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        _resources: &egui_wgpu::CallbackResources,
    ) {
        self.draw(pass);
    }
}
