//! The gRPC codec of `reyes.v1`: prost's, except that the encoder reserves a message's whole
//! encoded length before writing it. tonic's encode buffer starts at 8 KiB and prost writes a
//! message field by field, so a 1 MiB PRIMS, JUNK or RESULT batch grew it by doubling, seven
//! reallocations copying what was written so far (and touching fresh pages each time): measured
//! as a tenth of the master's CPU at 32 workers (docs/scaling.md, session 24). Every gRPC test
//! (in-process on loopback, e2e with real processes) goes through it.

use prost::Message;
use std::marker::PhantomData;
use tonic::Status;
use tonic::codec::{BufferSettings, Codec, EncodeBuf, Encoder};

/// [`tonic_prost::ProstCodec`] with [`ReservingEncoder`] (the generated services name it).
#[derive(Debug, Clone, Copy)]
pub struct ReservingCodec<T, U>(PhantomData<(T, U)>);

impl<T, U> Default for ReservingCodec<T, U> {
    fn default() -> Self {
        Self(PhantomData)
    }
}

impl<T, U> Codec for ReservingCodec<T, U>
where
    T: Message + Send + 'static,
    U: Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ReservingEncoder<T>;
    type Decoder = <tonic_prost::ProstCodec<T, U> as Codec>::Decoder;

    fn encoder(&mut self) -> Self::Encoder {
        ReservingEncoder(PhantomData)
    }

    fn decoder(&mut self) -> Self::Decoder {
        // tonic's decoder already reserves a message's whole length from its header.
        tonic_prost::ProstCodec::<T, U>::default().decoder()
    }
}

/// Encodes a prost message into room reserved for all of it at once.
#[derive(Debug, Clone, Copy)]
pub struct ReservingEncoder<T>(PhantomData<T>);

impl<T: Message> Encoder for ReservingEncoder<T> {
    type Item = T;
    type Error = Status;

    fn encode(&mut self, item: T, buf: &mut EncodeBuf<'_>) -> Result<(), Status> {
        buf.reserve(item.encoded_len());
        item.encode(buf).map_err(|e| Status::internal(format!("encoding a message: {e}")))
    }

    fn buffer_settings(&self) -> BufferSettings {
        BufferSettings::default()
    }
}
