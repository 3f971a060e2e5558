// A small JSON reader for the host tests (objects, arrays, strings without \u escapes beyond
// ASCII, numbers, true/false/null). Host only: uses the STL. Throws std::runtime_error.
#ifndef BATWING_FW_HOST_TEST_JSON_MINI_H
#define BATWING_FW_HOST_TEST_JSON_MINI_H

#include <cstdlib>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace json {

struct Value {
  enum Kind { kNull, kBool, kNumber, kString, kArray, kObject } kind = kNull;
  bool b = false;
  double num = 0.0;
  std::string str;
  std::vector<Value> arr;
  std::map<std::string, Value> obj;

  bool is_null() const { return kind == kNull; }
  const Value& operator[](const std::string& key) const {
    auto it = obj.find(key);
    if (kind != kObject || it == obj.end()) throw std::runtime_error("json: no key '" + key + "'");
    return it->second;
  }
  const Value& operator[](size_t i) const {
    if (kind != kArray || i >= arr.size()) throw std::runtime_error("json: bad index");
    return arr[i];
  }
  bool has(const std::string& key) const { return kind == kObject && obj.count(key) != 0; }
  size_t size() const { return kind == kArray ? arr.size() : obj.size(); }
  const std::string& s() const {
    if (kind != kString) throw std::runtime_error("json: not a string");
    return str;
  }
  double n() const {
    if (kind != kNumber) throw std::runtime_error("json: not a number");
    return num;
  }
  long long i() const { return static_cast<long long>(n()); }
};

class Parser {
 public:
  explicit Parser(const std::string& text) : t_(text), p_(0) {}
  Value parse() {
    Value v = value();
    ws();
    if (p_ != t_.size()) fail("trailing characters");
    return v;
  }

 private:
  [[noreturn]] void fail(const char* what) {
    throw std::runtime_error(std::string("json: ") + what + " at offset " + std::to_string(p_));
  }
  void ws() {
    while (p_ < t_.size() && (t_[p_] == ' ' || t_[p_] == '\n' || t_[p_] == '\r' || t_[p_] == '\t'))
      ++p_;
  }
  bool lit(const char* s) {
    const std::string w(s);
    if (t_.compare(p_, w.size(), w) == 0) {
      p_ += w.size();
      return true;
    }
    return false;
  }
  Value value() {
    ws();
    if (p_ >= t_.size()) fail("unexpected end");
    Value v;
    const char c = t_[p_];
    if (c == '{') {
      v.kind = Value::kObject;
      ++p_;
      ws();
      if (t_[p_] == '}') { ++p_; return v; }
      for (;;) {
        ws();
        std::string k = string();
        ws();
        if (t_[p_++] != ':') fail("expected ':'");
        v.obj[k] = value();
        ws();
        if (t_[p_] == ',') { ++p_; continue; }
        if (t_[p_] == '}') { ++p_; return v; }
        fail("expected ',' or '}'");
      }
    }
    if (c == '[') {
      v.kind = Value::kArray;
      ++p_;
      ws();
      if (t_[p_] == ']') { ++p_; return v; }
      for (;;) {
        v.arr.push_back(value());
        ws();
        if (t_[p_] == ',') { ++p_; continue; }
        if (t_[p_] == ']') { ++p_; return v; }
        fail("expected ',' or ']'");
      }
    }
    if (c == '"') {
      v.kind = Value::kString;
      v.str = string();
      return v;
    }
    if (lit("true")) { v.kind = Value::kBool; v.b = true; return v; }
    if (lit("false")) { v.kind = Value::kBool; v.b = false; return v; }
    if (lit("null")) return v;
    char* end = nullptr;
    v.num = std::strtod(t_.c_str() + p_, &end);
    if (end == t_.c_str() + p_) fail("bad value");
    p_ = static_cast<size_t>(end - t_.c_str());
    v.kind = Value::kNumber;
    return v;
  }
  std::string string() {
    if (t_[p_] != '"') fail("expected string");
    ++p_;
    std::string out;
    while (p_ < t_.size() && t_[p_] != '"') {
      char c = t_[p_++];
      if (c == '\\') {
        const char e = t_[p_++];
        switch (e) {
          case 'n': out += '\n'; break;
          case 't': out += '\t'; break;
          case 'r': out += '\r'; break;
          case 'b': out += '\b'; break;
          case 'f': out += '\f'; break;
          case 'u': {
            const long cp = std::strtol(t_.substr(p_, 4).c_str(), nullptr, 16);
            p_ += 4;
            if (cp > 0x7F) fail("non-ASCII \\u escape");
            out += static_cast<char>(cp);
            break;
          }
          default: out += e;
        }
      } else {
        out += c;
      }
    }
    if (p_ >= t_.size()) fail("unterminated string");
    ++p_;
    return out;
  }
  const std::string& t_;
  size_t p_;
};

inline Value parse(const std::string& text) { return Parser(text).parse(); }

}  // namespace json

#endif  // BATWING_FW_HOST_TEST_JSON_MINI_H
