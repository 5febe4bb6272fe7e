//! Integration tests of `model`: the networks, their weight files, kernels, the text encoder and the
//! shipped model.
//! One binary per floor (each links candle and wgpu once); one module per topic.

mod amx;
mod attention;
mod candle_conv_grad;
mod denoiser;
mod kernels_grad;
mod shipped_model;
mod text_encoder;
mod vae;
mod weights;
