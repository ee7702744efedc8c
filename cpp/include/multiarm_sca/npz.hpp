// Reading the arrays of an .npz archive as numpy's np.savez writes it (a zip of .npy files,
// stored without compression; zip64 records are understood), plus the SHA-256 and CRC-32
// digests the model file needs. Header-only, C++17, no dependency.
//
// Only what the model file format uses is decoded: 0-, 1- and 2-dimensional arrays of any
// fixed-size numeric or unicode dtype, C or Fortran order, either byte order. Every array
// keeps its raw bytes in C order (numpy's tobytes()), so that checksums computed here are the
// ones Python computes.
#pragma once

#include <algorithm>
#include <array>
#include <iterator>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace multiarm_sca {

/// A problem with an archive or an array; `what()` says what, without the file name.
class NpzError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

namespace detail {

inline uint16_t le16(const unsigned char* p) { return uint16_t(p[0] | (p[1] << 8)); }
inline uint32_t le32(const unsigned char* p) {
  return uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) | (uint32_t(p[3]) << 24);
}
inline uint64_t le64(const unsigned char* p) {
  return uint64_t(le32(p)) | (uint64_t(le32(p + 4)) << 32);
}

inline bool host_little_endian() {
  const uint16_t one = 1;
  unsigned char b;
  std::memcpy(&b, &one, 1);
  return b == 1;
}

/// CRC-32 (zip's polynomial 0xEDB88320).
inline uint32_t crc32(const unsigned char* data, size_t n) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) c = table[(c ^ data[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

}  // namespace detail

/// Incremental SHA-256 (FIPS 180-4); `hexdigest()` as Python's hashlib.
class Sha256 {
 public:
  Sha256() { reset(); }
  void reset() {
    static const uint32_t init[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                     0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    std::memcpy(h_, init, sizeof h_);
    len_ = 0;
    fill_ = 0;
  }
  void update(const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    len_ += n;
    while (n > 0) {
      size_t take = std::min(n, size_t(64) - fill_);
      std::memcpy(buf_ + fill_, p, take);
      fill_ += take;
      p += take;
      n -= take;
      if (fill_ == 64) {
        block(buf_);
        fill_ = 0;
      }
    }
  }
  void update(const std::string& s) { update(s.data(), s.size()); }
  std::string hexdigest() {
    uint64_t bits = len_ * 8;
    unsigned char pad = 0x80;
    update(&pad, 1);
    unsigned char zero = 0;
    while (fill_ != 56) update(&zero, 1);
    unsigned char lenb[8];
    for (int i = 0; i < 8; ++i) lenb[i] = (unsigned char)(bits >> (56 - 8 * i));
    update(lenb, 8);
    static const char* hex = "0123456789abcdef";
    std::string out;
    for (uint32_t v : h_)
      for (int s = 28; s >= 0; s -= 4) out += hex[(v >> s) & 0xF];
    return out;
  }

 private:
  static uint32_t rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }
  void block(const unsigned char* b) {
    static const uint32_t k[64] = {
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
        0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
        0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
        0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
        0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
        0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
        0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
        0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
        0xc67178f2};
    uint32_t w[64];
    for (int i = 0; i < 16; ++i)
      w[i] = (uint32_t(b[4 * i]) << 24) | (uint32_t(b[4 * i + 1]) << 16) |
             (uint32_t(b[4 * i + 2]) << 8) | uint32_t(b[4 * i + 3]);
    for (int i = 16; i < 64; ++i) {
      uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
      uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = h_[0], bb = h_[1], c = h_[2], d = h_[3], e = h_[4], f = h_[5], g = h_[6],
             h = h_[7];
    for (int i = 0; i < 64; ++i) {
      uint32_t S1 = rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25);
      uint32_t ch = (e & f) ^ (~e & g);
      uint32_t t1 = h + S1 + ch + k[i] + w[i];
      uint32_t S0 = rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22);
      uint32_t maj = (a & bb) ^ (a & c) ^ (bb & c);
      uint32_t t2 = S0 + maj;
      h = g;
      g = f;
      f = e;
      e = d + t1;
      d = c;
      c = bb;
      bb = a;
      a = t1 + t2;
    }
    h_[0] += a;
    h_[1] += bb;
    h_[2] += c;
    h_[3] += d;
    h_[4] += e;
    h_[5] += f;
    h_[6] += g;
    h_[7] += h;
  }
  uint32_t h_[8];
  uint64_t len_;
  size_t fill_;
  unsigned char buf_[64];
};

/// One array of an .npy file: dtype, shape and raw bytes in C order.
struct NpyArray {
  char kind = '?';         ///< numpy dtype kind: 'f', 'i', 'u', 'b', 'c', 'U', 'S', 'O', 'V'
  char byteorder = '|';    ///< '<', '>' or '|'
  size_t itemsize = 0;     ///< bytes per element (unicode: 4 per character)
  std::string descr;       ///< the header's descr, e.g. "<f8"
  std::vector<size_t> shape;
  std::vector<unsigned char> bytes;  ///< C-order element bytes (numpy's tobytes())

  size_t ndim() const { return shape.size(); }
  size_t size() const {
    size_t n = 1;
    for (size_t s : shape) n *= s;
    return n;
  }

  /// numpy's str(dtype): the type name for native byte order ("float64"), else the descr.
  std::string dtype_str() const {
    const bool native = byteorder == '|' || (byteorder == '<') == detail::host_little_endian();
    if (kind == 'U' || kind == 'S' || kind == 'V' || kind == 'O' || !native) {
      if (kind == 'O') return "object";
      if (kind == 'U') return std::string(1, byteorder == '|' ? '<' : byteorder) + "U" +
                              std::to_string(itemsize / 4);
      return descr;
    }
    const std::string bits = std::to_string(8 * itemsize);
    switch (kind) {
      case 'f': return "float" + bits;
      case 'i': return "int" + bits;
      case 'u': return "uint" + bits;
      case 'c': return "complex" + bits;
      case 'b': return "bool";
      default: return descr;
    }
  }

  /// Python's str(shape): "()", "(3,)", "(3, 2)".
  std::string shape_str() const {
    if (shape.empty()) return "()";
    std::string s = "(";
    for (size_t i = 0; i < shape.size(); ++i) {
      if (i) s += ", ";
      s += std::to_string(shape[i]);
    }
    return s + (shape.size() == 1 ? ",)" : ")");
  }

  /// Element i as a double (kinds f, i, u of 1–8 bytes, either byte order).
  double number(size_t i) const {
    unsigned char b[8];
    const unsigned char* p = bytes.data() + i * itemsize;
    const bool swap = byteorder != '|' && (byteorder == '<') != detail::host_little_endian();
    for (size_t k = 0; k < itemsize; ++k) b[k] = swap ? p[itemsize - 1 - k] : p[k];
    switch (kind) {
      case 'f':
        if (itemsize == 8) { double v; std::memcpy(&v, b, 8); return v; }
        if (itemsize == 4) { float v; std::memcpy(&v, b, 4); return v; }
        break;
      case 'i':
        if (itemsize == 8) { int64_t v; std::memcpy(&v, b, 8); return double(v); }
        if (itemsize == 4) { int32_t v; std::memcpy(&v, b, 4); return v; }
        if (itemsize == 2) { int16_t v; std::memcpy(&v, b, 2); return v; }
        if (itemsize == 1) return double(int8_t(b[0]));
        break;
      case 'u':
        if (itemsize == 8) { uint64_t v; std::memcpy(&v, b, 8); return double(v); }
        if (itemsize == 4) { uint32_t v; std::memcpy(&v, b, 4); return v; }
        if (itemsize == 2) { uint16_t v; std::memcpy(&v, b, 2); return v; }
        if (itemsize == 1) return b[0];
        break;
      default: break;
    }
    throw NpzError("array of dtype " + dtype_str() + " is not numeric");
  }

  /// Element i of an int64 array (exact).
  int64_t int64(size_t i) const {
    if (kind != 'i' || itemsize != 8) throw NpzError("array is not int64");
    unsigned char b[8];
    const unsigned char* p = bytes.data() + i * 8;
    const bool swap = byteorder != '|' && (byteorder == '<') != detail::host_little_endian();
    for (size_t k = 0; k < 8; ++k) b[k] = swap ? p[7 - k] : p[k];
    int64_t v;
    std::memcpy(&v, b, 8);
    return v;
  }

  /// Element i of a unicode array as UTF-8, trailing NULs stripped (numpy's str(a[i])).
  std::string text(size_t i) const {
    if (kind != 'U') throw NpzError("array is not a unicode string array");
    const size_t n = itemsize / 4;
    const unsigned char* p = bytes.data() + i * itemsize;
    const bool big = byteorder == '>';
    std::vector<uint32_t> cps(n);
    for (size_t k = 0; k < n; ++k) {
      const unsigned char* c = p + 4 * k;
      cps[k] = big ? (uint32_t(c[0]) << 24) | (uint32_t(c[1]) << 16) | (uint32_t(c[2]) << 8) | c[3]
                   : detail::le32(c);
    }
    while (!cps.empty() && cps.back() == 0) cps.pop_back();
    std::string out;
    for (uint32_t cp : cps) {
      if (cp < 0x80) {
        out += char(cp);
      } else if (cp < 0x800) {
        out += char(0xC0 | (cp >> 6));
        out += char(0x80 | (cp & 0x3F));
      } else if (cp < 0x10000) {
        out += char(0xE0 | (cp >> 12));
        out += char(0x80 | ((cp >> 6) & 0x3F));
        out += char(0x80 | (cp & 0x3F));
      } else if (cp < 0x110000) {
        out += char(0xF0 | (cp >> 18));
        out += char(0x80 | ((cp >> 12) & 0x3F));
        out += char(0x80 | ((cp >> 6) & 0x3F));
        out += char(0x80 | (cp & 0x3F));
      } else {
        throw NpzError("unicode array holds an invalid code point");
      }
    }
    return out;
  }
};

namespace detail {

/// Parse the value of key `key` in the .npy header dict (a Python literal).
inline std::string header_value(const std::string& h, const std::string& key) {
  const std::string k1 = "'" + key + "'";
  size_t p = h.find(k1);
  if (p == std::string::npos) throw NpzError("npy header has no '" + key + "'");
  p = h.find(':', p + k1.size());
  if (p == std::string::npos) throw NpzError("npy header is malformed");
  ++p;
  while (p < h.size() && h[p] == ' ') ++p;
  if (p >= h.size()) throw NpzError("npy header is malformed");
  size_t end;
  if (h[p] == '\'' || h[p] == '"') {
    end = h.find(h[p], p + 1);
    if (end == std::string::npos) throw NpzError("npy header is malformed");
    return h.substr(p, end - p + 1);
  }
  if (h[p] == '(' || h[p] == '[') {
    end = h.find(h[p] == '(' ? ')' : ']', p);
    if (end == std::string::npos) throw NpzError("npy header is malformed");
    return h.substr(p, end - p + 1);
  }
  end = h.find_first_of(",}", p);
  if (end == std::string::npos) throw NpzError("npy header is malformed");
  size_t e = end;
  while (e > p && h[e - 1] == ' ') --e;
  return h.substr(p, e - p);
}

/// Decode one .npy file (numpy format versions 1.0, 2.0 and 3.0).
inline NpyArray parse_npy(const unsigned char* data, size_t n) {
  static const unsigned char magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (n < 10 || std::memcmp(data, magic, 6) != 0) throw NpzError("not an .npy array");
  const unsigned major = data[6];
  size_t hlen, start;
  if (major == 1) {
    hlen = le16(data + 8);
    start = 10;
  } else if (major == 2 || major == 3) {
    if (n < 12) throw NpzError("truncated .npy header");
    hlen = le32(data + 8);
    start = 12;
  } else {
    throw NpzError("unsupported .npy format version " + std::to_string(major));
  }
  if (start + hlen > n) throw NpzError("truncated .npy header");
  const std::string h(reinterpret_cast<const char*>(data + start), hlen);
  NpyArray a;
  std::string descr = header_value(h, "descr");
  if (descr.empty() || (descr[0] != '\'' && descr[0] != '"'))
    throw NpzError("structured dtype " + descr + " is not supported");
  descr = descr.substr(1, descr.size() - 2);
  a.descr = descr;
  if (descr.size() < 2) throw NpzError("unknown dtype '" + descr + "'");
  size_t i = 0;
  if (descr[0] == '<' || descr[0] == '>' || descr[0] == '|' || descr[0] == '=') {
    a.byteorder = descr[0] == '=' ? (host_little_endian() ? '<' : '>') : descr[0];
    i = 1;
  }
  a.kind = descr[i];
  const std::string digits = descr.substr(i + 1);
  if (a.kind == 'O') throw NpzError("Object arrays cannot be loaded when allow_pickle=False");
  if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos)
    throw NpzError("unknown dtype '" + descr + "'");
  const size_t count = std::stoul(digits);
  a.itemsize = a.kind == 'U' ? 4 * count : count;
  if (std::string("fiubcUSV").find(a.kind) == std::string::npos)
    throw NpzError("unknown dtype '" + descr + "'");
  const std::string fortran = header_value(h, "fortran_order");
  if (fortran != "True" && fortran != "False") throw NpzError("npy header is malformed");
  const std::string shape = header_value(h, "shape");
  if (shape.size() < 2 || shape.front() != '(' || shape.back() != ')')
    throw NpzError("npy header is malformed");
  std::string dims = shape.substr(1, shape.size() - 2);
  size_t p = 0;
  while (p < dims.size()) {
    size_t q = dims.find(',', p);
    std::string tok = dims.substr(p, q == std::string::npos ? std::string::npos : q - p);
    size_t b = tok.find_first_not_of(' '), e = tok.find_last_not_of(' ');
    if (b != std::string::npos) {
      tok = tok.substr(b, e - b + 1);
      if (tok.find_first_not_of("0123456789") != std::string::npos)
        throw NpzError("npy header is malformed");
      a.shape.push_back(std::stoull(tok));
    }
    if (q == std::string::npos) break;
    p = q + 1;
  }
  if (a.shape.size() > 2) throw NpzError("arrays of more than 2 dimensions are not supported");
  const size_t nbytes = a.size() * a.itemsize;
  const size_t body = start + hlen;
  if (n - body < nbytes) throw NpzError("truncated .npy data");
  a.bytes.assign(data + body, data + body + nbytes);
  if (fortran == "True" && a.shape.size() == 2 && a.shape[0] > 1 && a.shape[1] > 1) {
    const size_t r = a.shape[0], c = a.shape[1], w = a.itemsize;
    std::vector<unsigned char> t(nbytes);
    for (size_t ii = 0; ii < r; ++ii)
      for (size_t jj = 0; jj < c; ++jj)
        std::memcpy(&t[(ii * c + jj) * w], data + body + (jj * r + ii) * w, w);
    a.bytes.swap(t);
  }
  return a;
}

}  // namespace detail

/// Whether `path` has a zip end-of-central-directory record (Python's zipfile.is_zipfile).
inline bool is_zipfile(const std::vector<unsigned char>& d) {
  if (d.size() < 22) return false;
  const size_t lo = d.size() > 22 + 65535 ? d.size() - 22 - 65535 : 0;
  for (size_t p = d.size() - 22 + 1; p-- > lo;)
    if (d[p] == 'P' && d[p + 1] == 'K' && d[p + 2] == 5 && d[p + 3] == 6) return true;
  return false;
}

/// The arrays of an .npz archive held in memory, by name (".npy" suffix removed).
/// Raises NpzError for a damaged archive (bad offsets, CRC mismatch) or an unsupported entry.
inline std::map<std::string, NpyArray> read_npz(const std::vector<unsigned char>& d) {
  using detail::le16;
  using detail::le32;
  using detail::le64;
  if (!is_zipfile(d)) throw NpzError("not a zip archive");
  size_t eocd = std::string::npos;
  const size_t lo = d.size() > 22 + 65535 ? d.size() - 22 - 65535 : 0;
  for (size_t p = d.size() - 22 + 1; p-- > lo;)
    if (le32(&d[p]) == 0x06054b50u) {
      eocd = p;
      break;
    }
  uint64_t n_entries = le16(&d[eocd + 10]);
  uint64_t cd_size = le32(&d[eocd + 12]);
  uint64_t cd_off = le32(&d[eocd + 16]);
  if (eocd >= 20 && le32(&d[eocd - 20]) == 0x07064b50u) {  // zip64 locator
    const uint64_t z = le64(&d[eocd - 20 + 8]);
    if (z + 56 > d.size() || le32(&d[z]) != 0x06064b50u)
      throw NpzError("bad zip64 end of central directory");
    n_entries = le64(&d[z + 32]);
    cd_size = le64(&d[z + 40]);
    cd_off = le64(&d[z + 48]);
  }
  if (cd_off > d.size() || cd_size > d.size() - cd_off)
    throw NpzError("central directory outside the file");
  std::map<std::string, NpyArray> out;
  size_t p = size_t(cd_off);
  for (uint64_t e = 0; e < n_entries; ++e) {
    if (p + 46 > d.size() || le32(&d[p]) != 0x02014b50u)
      throw NpzError("bad central directory entry");
    const uint16_t flags = le16(&d[p + 8]);
    const uint16_t method = le16(&d[p + 10]);
    const uint32_t crc = le32(&d[p + 16]);
    uint64_t csize = le32(&d[p + 20]);
    uint64_t usize = le32(&d[p + 24]);
    const uint16_t nlen = le16(&d[p + 28]), xlen = le16(&d[p + 30]), clen = le16(&d[p + 32]);
    uint64_t loff = le32(&d[p + 42]);
    if (p + 46 + nlen + xlen + clen > d.size()) throw NpzError("bad central directory entry");
    std::string name(reinterpret_cast<const char*>(&d[p + 46]), nlen);
    // zip64 extra field: the 64-bit values of the fields that are 0xFFFFFFFF, in order
    size_t x = p + 46 + nlen;
    const size_t xend = x + xlen;
    while (x + 4 <= xend) {
      const uint16_t id = le16(&d[x]), sz = le16(&d[x + 2]);
      if (x + 4 + sz > xend) break;
      if (id == 0x0001) {
        size_t q = x + 4;
        if (usize == 0xFFFFFFFFu && q + 8 <= x + 4 + sz) { usize = le64(&d[q]); q += 8; }
        if (csize == 0xFFFFFFFFu && q + 8 <= x + 4 + sz) { csize = le64(&d[q]); q += 8; }
        if (loff == 0xFFFFFFFFu && q + 8 <= x + 4 + sz) { loff = le64(&d[q]); q += 8; }
      }
      x += 4 + sz;
    }
    p += 46 + nlen + xlen + clen;
    if (flags & 1) throw NpzError("entry '" + name + "' is encrypted");
    if (method != 0)
      throw NpzError("entry '" + name + "' is compressed (method " + std::to_string(method) +
                     "); model files are written uncompressed by np.savez");
    if (loff + 30 > d.size() || le32(&d[loff]) != 0x04034b50u)
      throw NpzError("bad local header of entry '" + name + "'");
    const size_t data = size_t(loff) + 30 + le16(&d[loff + 26]) + le16(&d[loff + 28]);
    if (csize != usize || data > d.size() || usize > d.size() - data)
      throw NpzError("entry '" + name + "' extends past the end of the file");
    if (detail::crc32(&d[data], size_t(usize)) != crc)
      throw NpzError("Bad CRC-32 for file '" + name + "'");
    std::string key = name;
    if (key.size() > 4 && key.compare(key.size() - 4, 4, ".npy") == 0)
      key = key.substr(0, key.size() - 4);
    try {
      out[key] = detail::parse_npy(&d[data], size_t(usize));
    } catch (const NpzError& err) {
      throw NpzError("array '" + key + "': " + err.what());
    }
  }
  return out;
}

/// The whole content of a file (NpzError if it cannot be read).
inline std::vector<unsigned char> read_file_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw NpzError("cannot open");
  std::vector<unsigned char> d((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  return d;
}

}  // namespace multiarm_sca
