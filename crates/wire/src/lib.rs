//! The pcs wire protocol: how one camera's point cloud frame travels as UDP
//! multicast datagrams, shared by the publisher and every client.
//!
//! This crate is for: the 8-byte [`WirePoint`] and its RGB555 colour; both
//! datagram formats — version 1 (44-byte header, 8-byte points) and version
//! 2 (44-byte header with a field id, points as exponential-Golomb coded
//! differences, about 3 bytes a point, every datagram decodable alone, an
//! optional HMAC-SHA-256 tag under an [`AuthKey`]); strict validation of
//! received datagrams of either version ([`decode`], [`decode_with`],
//! [`decode_into`]), a named error per rule; splitting a frame into
//! datagrams ([`FrameEncoder`], [`encode_frame`]); reassembling one
//! camera's datagrams into frames with bounded memory ([`Reassembler`]),
//! dropping other fields' and unauthenticated datagrams; and the default
//! multicast groups and ports ([`default_group`], [`default_port`]).
//!
//! It is not for: sockets, threads, merging several cameras (see the
//! `pcs-client` crate), or anything about how points are produced; nor
//! encryption (the tag authenticates, it does not hide). It depends on
//! nothing of pcs, only on `thiserror`, `hmac` and `sha2` and std, so a
//! team can take it alone.
//!
//! The normative description is `docs/PROTOCOL.md`; this crate implements it.
//! All decoding is panic-free on arbitrary input and uses no `unsafe`.

#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

mod auth;
mod compact;
mod datagram;
mod endpoint;
mod parity;
#[cfg(test)]
mod parity_tests;
mod point;
mod reassembly;
#[cfg(test)]
mod reassembly_tests;
mod v2;
#[cfg(test)]
mod v2_tests;

pub use auth::{AuthKey, KeyError, MAX_KEY_LEN, MIN_KEY_LEN, TAG_LEN};
pub use datagram::{
    Datagram, DatagramHeader, DecodeError, DecodeErrorKind, EncodeError, FrameEncoder, FrameHeader,
    HEADER_LEN, MAGIC, MAX_DATAGRAM_LEN, MAX_POINTS_PER_DATAGRAM, MAX_POINTS_PER_FRAME,
    PROTOCOL_VERSION, Points, datagram_count_for, decode, decode_into, decode_with, encode_frame,
};
pub use endpoint::{
    DEFAULT_CAMERA_IDS, DEFAULT_GROUP_PREFIX, DEFAULT_INTERFACE, DEFAULT_PORT_BASE, DEFAULT_TTL,
    default_group, default_port,
};
pub use parity::{
    MAX_PARITY_GROUP, PARITY_HEADER_LEN, PARITY_VERSION_2, ParityDatagram, decode_parity,
    encode_parity, is_parity,
};
pub use point::{POINT_LEN, WirePoint, pack_rgb555, unpack_rgb555};
pub use reassembly::{
    ABANDONED_MEMORY, CompletedFrame, DEFAULT_INCOMPLETE_TIMEOUT, DEFAULT_MAX_FRAMES_IN_PROGRESS,
    DEFAULT_MAX_POINTS_IN_FRAME, DEFAULT_RESTART_SEQ_GAP, DecodeErrorCounts, RAW_BYTES_PER_POINT,
    RESTART_AFTER_SILENCE, Reassembler, ReassemblerConfig, ReassemblyStats, seq_is_newer,
};
pub use v2::{
    FLAG_TAGGED, HEADER_LEN_V2, MAX_POINTS_PER_DATAGRAM_V2, PROTOCOL_VERSION_2, V2Options,
};
