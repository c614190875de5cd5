// The byte encodings the store keeps point sets and per-grain values in, the same for every
// backend (a BLOB in SQLite, a BYTEA in PostgreSQL).
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "engine/vec3.hpp"
#include "store/records.hpp"

namespace taplab::store {

// ---- Encoding of point sets: N*3 little-endian IEEE-754 doubles, x0 y0 z0 x1 y1 z1 ...
// ---- Exact: the bytes of each double are copied, never formatted or rounded.

std::vector<std::byte> encode_points(std::span<const engine::Vec3> points);
// Throws StoreError if the size is not a multiple of 24 bytes.
std::vector<engine::Vec3> decode_points(std::span<const std::byte> bytes);

// ---- Encoding of per-grain values: N little-endian IEEE-754 doubles, copied bit for bit.

std::vector<std::byte> encode_doubles(std::span<const double> values);
// Throws StoreError if the size is not a multiple of 8 bytes.
std::vector<double> decode_doubles(std::span<const std::byte> bytes);

}  // namespace taplab::store
