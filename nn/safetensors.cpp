#include "nn/safetensors.h"

#include <cctype>
#include <cstring>
#include <fstream>

#include "engine/core/error.h"
#include "engine/core/json_writer.h"

namespace strehl::nn {
namespace {

// The largest header we accept (the format's own limit is 100 MB).
constexpr uint64_t kMaxHeaderBytes = 100'000'000;

// Just enough JSON for a safetensors header: objects, arrays, strings, integers (and the literals).
struct Json {
  enum class Type { null, boolean, number, string, array, object } type = Type::null;
  double number = 0;
  std::string text;
  std::vector<Json> items;
  std::vector<std::pair<std::string, Json>> members;
  const Json* member(const std::string& key) const {
    for (const auto& [k, v] : members)
      if (k == key) return &v;
    return nullptr;
  }
};

class JsonParser {
 public:
  JsonParser(const std::string& text, const std::string& path) : s_(text), path_(path) {}
  Json parse_document() {
    Json v = value();
    skip_space();
    if (pos_ != s_.size()) error("trailing characters");
    return v;
  }

 private:
  [[noreturn]] void error(const char* what) const {
    fail("safetensors file ", path_, ": bad JSON header (", what, " at byte ", pos_, ")");
  }
  void skip_space() {
    while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_;
  }
  char peek() {
    skip_space();
    if (pos_ >= s_.size()) error("unexpected end");
    return s_[pos_];
  }
  void expect(char c) {
    if (peek() != c) error("unexpected character");
    ++pos_;
  }
  Json value() {
    char c = peek();
    if (c == '{') return object();
    if (c == '[') return array();
    if (c == '"') {
      Json v;
      v.type = Json::Type::string;
      v.text = string();
      return v;
    }
    if (c == '-' || std::isdigit(static_cast<unsigned char>(c))) return number();
    for (const char* word : {"true", "false", "null"})
      if (s_.compare(pos_, std::strlen(word), word) == 0) {
        pos_ += std::strlen(word);
        Json v;
        v.type = word[0] == 'n' ? Json::Type::null : Json::Type::boolean;
        return v;
      }
    error("unexpected value");
  }
  Json object() {
    Json v;
    v.type = Json::Type::object;
    expect('{');
    if (peek() == '}') return ++pos_, v;
    for (;;) {
      if (peek() != '"') error("expected a key");
      std::string key = string();
      expect(':');
      v.members.emplace_back(std::move(key), value());
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      expect('}');
      return v;
    }
  }
  Json array() {
    Json v;
    v.type = Json::Type::array;
    expect('[');
    if (peek() == ']') return ++pos_, v;
    for (;;) {
      v.items.push_back(value());
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      expect(']');
      return v;
    }
  }
  std::string string() {
    expect('"');
    std::string out;
    while (pos_ < s_.size() && s_[pos_] != '"') {
      char c = s_[pos_++];
      if (c != '\\') {
        out += c;
        continue;
      }
      if (pos_ >= s_.size()) error("unterminated escape");
      char e = s_[pos_++];
      switch (e) {
        case 'n': out += '\n'; break;
        case 't': out += '\t'; break;
        case 'r': out += '\r'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'u': {  // names are ASCII in practice; keep BMP code points as UTF-8
          if (pos_ + 4 > s_.size()) error("short \\u escape");
          unsigned code = std::stoul(s_.substr(pos_, 4), nullptr, 16);
          pos_ += 4;
          if (code < 0x80) out += char(code);
          else if (code < 0x800) out += char(0xC0 | (code >> 6)), out += char(0x80 | (code & 0x3F));
          else out += char(0xE0 | (code >> 12)), out += char(0x80 | ((code >> 6) & 0x3F)), out += char(0x80 | (code & 0x3F));
          break;
        }
        default: out += e;  // \" \\ \/
      }
    }
    if (pos_ >= s_.size()) error("unterminated string");
    ++pos_;
    return out;
  }
  Json number() {
    size_t start = pos_;
    while (pos_ < s_.size() && (std::isdigit(static_cast<unsigned char>(s_[pos_])) || std::strchr("+-.eE", s_[pos_])))
      ++pos_;
    Json v;
    v.type = Json::Type::number;
    v.number = std::stod(s_.substr(start, pos_ - start));
    return v;
  }
  const std::string& s_;
  const std::string& path_;
  size_t pos_ = 0;
};

std::vector<int64_t> integers(const Json* v, const std::string& path, const std::string& name, const char* key) {
  STREHL_REQUIRE(v && v->type == Json::Type::array, "safetensors file ", path, ": tensor '", name, "' has no '", key,
                 "' array");
  std::vector<int64_t> out;
  for (const Json& item : v->items) {
    STREHL_REQUIRE(item.type == Json::Type::number && item.number >= 0 && item.number == double(int64_t(item.number)),
                   "safetensors file ", path, ": tensor '", name, "' has a bad '", key, "' entry");
    out.push_back(int64_t(item.number));
  }
  return out;
}

int64_t product(const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

}  // namespace

void write_safetensors(const std::string& path, const std::vector<NamedArray>& arrays) {
  std::string header = "{";
  uint64_t offset = 0;
  for (size_t i = 0; i < arrays.size(); ++i) {
    const NamedArray& a = arrays[i];
    STREHL_REQUIRE(int64_t(a.data.size()) == product(a.shape), "safetensors: tensor '", a.name, "' has ",
                   a.data.size(), " values for its shape");
    uint64_t end = offset + a.data.size() * sizeof(float);
    header += (i ? "," : "") + json_quote(a.name) + ":{\"dtype\":\"F32\",\"shape\":[";
    for (size_t d = 0; d < a.shape.size(); ++d) header += (d ? "," : "") + std::to_string(a.shape[d]);
    header += "],\"data_offsets\":[" + std::to_string(offset) + "," + std::to_string(end) + "]}";
    offset = end;
  }
  header += "}";
  header.append((8 - header.size() % 8) % 8, ' ');  // the data then starts 8-byte aligned
  std::ofstream out(path, std::ios::binary);
  STREHL_REQUIRE(out.good(), "cannot open ", path, " for writing");
  unsigned char length[8];
  for (int b = 0; b < 8; ++b) length[b] = static_cast<unsigned char>(uint64_t(header.size()) >> (8 * b));
  out.write(reinterpret_cast<const char*>(length), 8);
  out.write(header.data(), std::streamsize(header.size()));
  static_assert(sizeof(float) == 4, "safetensors F32 is 4 bytes");  // and x86/ARM hosts are little-endian
  for (const NamedArray& a : arrays)
    out.write(reinterpret_cast<const char*>(a.data.data()), std::streamsize(a.data.size() * sizeof(float)));
  out.flush();
  STREHL_REQUIRE(out.good(), "write to ", path, " failed");
}

std::vector<NamedArray> read_safetensors(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  STREHL_REQUIRE(in.good(), "cannot open safetensors file ", path);
  const uint64_t file_bytes = uint64_t(in.tellg());
  in.seekg(0);
  STREHL_REQUIRE(file_bytes >= 8, "safetensors file ", path, " is shorter than its 8-byte header length");
  unsigned char length[8];
  in.read(reinterpret_cast<char*>(length), 8);
  uint64_t header_bytes = 0;
  for (int b = 0; b < 8; ++b) header_bytes |= uint64_t(length[b]) << (8 * b);
  STREHL_REQUIRE(header_bytes <= kMaxHeaderBytes && header_bytes <= file_bytes - 8, "safetensors file ", path,
                 ": header length ", header_bytes, " does not fit a file of ", file_bytes, " bytes");
  std::string header(header_bytes, '\0');
  in.read(header.data(), std::streamsize(header_bytes));
  const uint64_t data_bytes = file_bytes - 8 - header_bytes;
  std::vector<char> data(data_bytes);
  in.read(data.data(), std::streamsize(data_bytes));
  STREHL_REQUIRE(in.good(), "safetensors file ", path, " could not be read");

  Json root = JsonParser(header, path).parse_document();
  STREHL_REQUIRE(root.type == Json::Type::object, "safetensors file ", path, ": the header is not a JSON object");
  std::vector<NamedArray> arrays;
  for (const auto& [name, entry] : root.members) {
    if (name == "__metadata__") continue;
    STREHL_REQUIRE(entry.type == Json::Type::object, "safetensors file ", path, ": entry '", name,
                   "' is not an object");
    const Json* dtype = entry.member("dtype");
    STREHL_REQUIRE(dtype && dtype->type == Json::Type::string, "safetensors file ", path, ": tensor '", name,
                   "' has no dtype");
    STREHL_REQUIRE(dtype->text == "F32", "safetensors file ", path, ": tensor '", name, "' has dtype ", dtype->text,
                   " (only F32 is read)");
    NamedArray a{name, integers(entry.member("shape"), path, name, "shape"), {}};
    std::vector<int64_t> offsets = integers(entry.member("data_offsets"), path, name, "data_offsets");
    STREHL_REQUIRE(offsets.size() == 2 && offsets[0] <= offsets[1] && uint64_t(offsets[1]) <= data_bytes,
                   "safetensors file ", path, ": tensor '", name, "' lies outside the data");
    STREHL_REQUIRE(offsets[1] - offsets[0] == product(a.shape) * int64_t(sizeof(float)), "safetensors file ", path,
                   ": tensor '", name, "' has ", offsets[1] - offsets[0], " bytes for its shape");
    a.data.resize(size_t(product(a.shape)));
    std::memcpy(a.data.data(), data.data() + offsets[0], a.data.size() * sizeof(float));
    arrays.push_back(std::move(a));
  }
  return arrays;
}

TensorsByName::TensorsByName(std::vector<NamedArray> arrays, std::string what) : what_(std::move(what)) {
  for (NamedArray& a : arrays) by_name_[a.name] = std::move(a);
}

const NamedArray& TensorsByName::require(const std::string& name, const Shape& shape, const std::string& whose,
                                         const std::string& hint) const {
  auto it = by_name_.find(name);
  STREHL_REQUIRE(it != by_name_.end(), what_, " has no tensor '", name, "' (shape ", shape.str(), ")");
  const Shape stored(it->second.shape);
  STREHL_REQUIRE(stored == shape, what_, ": tensor '", name, "' has shape ", stored.str(), " but ", whose, " expects ",
                 shape.str(), hint.empty() ? "" : " (" + hint + ")");
  return it->second;
}

void TensorsByName::refuse_unknown(const std::function<bool(const std::string&)>& known, const std::string& whose) const {
  for (const auto& [name, a] : by_name_)
    STREHL_REQUIRE(known(name), what_, " has tensor '", name, "' that ", whose, " does not have");
}

}  // namespace strehl::nn
