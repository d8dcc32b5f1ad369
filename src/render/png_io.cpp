// PNG reading and writing through libpng (the one file that includes it).
// libpng reports errors with longjmp, so the functions that call it keep only plain
// locals across setjmp and translate failures into tessera::Error afterwards.

#include <png.h>

#include <unistd.h>
#include <cassert>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <string>
#include <system_error>

#include "tessera/core/error.hpp"
#include "tessera/render/render.hpp"

namespace tessera {

Rgb8 Image::at(int x, int y) const {
  assert(x >= 0 && x < width && y >= 0 && y < height);
  const std::size_t i =
      3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x));
  return {rgb[i], rgb[i + 1], rgb[i + 2]};
}

void Image::set(int x, int y, Rgb8 color) {
  assert(x >= 0 && x < width && y >= 0 && y < height);
  const std::size_t i =
      3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x));
  rgb[i] = color[0];
  rgb[i + 1] = color[1];
  rgb[i + 2] = color[2];
}

namespace {

struct PngErrorSink {
  char message[256] = "";
};

void on_png_error(png_structp png, png_const_charp msg) {
  auto* sink = static_cast<PngErrorSink*>(png_get_error_ptr(png));
  if (sink != nullptr) std::snprintf(sink->message, sizeof sink->message, "%s", msg);
  png_longjmp(png, 1);
}

void on_png_warning(png_structp, png_const_charp) {}

// Returns true on success; on failure `sink` holds libpng's message (may be empty).
bool write_png_file(std::FILE* file, const Image& image, PngErrorSink* sink) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, sink, on_png_error, on_png_warning);
  if (png == nullptr) return false;
  png_infop info = png_create_info_struct(png);
  if (info == nullptr || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_init_io(png, file);
  // Level 3 + the Sub/Up filters: renders are large flat areas, so this is nearly as small
  // as level 9 and several times faster.
  png_set_compression_level(png, 3);
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_SUB | PNG_FILTER_UP);
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.width), static_cast<png_uint_32>(image.height), 8,
               PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_BASE, PNG_FILTER_TYPE_BASE);
  png_write_info(png, info);
  const std::size_t stride = 3 * static_cast<std::size_t>(image.width);
  for (int y = 0; y < image.height; ++y) {
    png_write_row(png, image.rgb.data() + stride * static_cast<std::size_t>(y));
  }
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return true;
}

// Decodes into `out`. Its pixel buffer is owned by the caller's object, so a longjmp out of
// png_read_row leaks nothing.
bool read_png_file(std::FILE* file, Image* out, PngErrorSink* sink) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, sink, on_png_error, on_png_warning);
  if (png == nullptr) return false;
  png_infop info = png_create_info_struct(png);
  if (info == nullptr || setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  png_init_io(png, file);
  png_read_info(png, info);
  const png_uint_32 w = png_get_image_width(png, info);
  const png_uint_32 h = png_get_image_height(png, info);
  const int color = png_get_color_type(png, info);
  if (png_get_bit_depth(png, info) == 16) png_set_strip_16(png);
  if (color == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if (color == PNG_COLOR_TYPE_GRAY || color == PNG_COLOR_TYPE_GRAY_ALPHA) {
    if (png_get_bit_depth(png, info) < 8) png_set_expand_gray_1_2_4_to_8(png);
    png_set_gray_to_rgb(png);
  }
  if (png_get_valid(png, info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(png);
  png_set_strip_alpha(png);
  png_read_update_info(png, info);
  if (png_get_rowbytes(png, info) != 3 * static_cast<std::size_t>(w) || w == 0 || h == 0 || w > 65535 ||
      h > 65535) {
    std::snprintf(sink->message, sizeof sink->message, "unsupported layout %ux%u", w, h);
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  out->width = static_cast<int>(w);
  out->height = static_cast<int>(h);
  out->rgb.assign(3 * static_cast<std::size_t>(w) * h, 0);  // bounded above, so no throw in practice
  for (png_uint_32 y = 0; y < h; ++y)
    png_read_row(png, out->rgb.data() + 3 * static_cast<std::size_t>(w) * y, nullptr);
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return true;
}

}  // namespace

void write_png(const Image& image, const std::filesystem::path& path) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() !=
          3 * static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height)) {
    throw Error(ErrorCode::kInvalidArgument, path.string() + ": cannot write an empty or inconsistent image");
  }
  // A per-process temp name in the target folder, renamed over the target only when complete.
  std::filesystem::path tmp = path;
  tmp += ".tmp" + std::to_string(::getpid());
  std::FILE* file = std::fopen(tmp.c_str(), "wb");
  if (file == nullptr) {
    throw Error(ErrorCode::kIo, path.string() + ": cannot write (" + std::strerror(errno) + ")");
  }
  PngErrorSink sink;
  const bool ok = write_png_file(file, image, &sink);
  const bool closed = std::fclose(file) == 0;
  if (!ok || !closed) {
    std::remove(tmp.c_str());
    throw Error(ErrorCode::kIo,
                path.string() + ": cannot write PNG" +
                    (sink.message[0] ? std::string(" (") + sink.message + ")" : std::string()));
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw Error(ErrorCode::kIo, path.string() + ": cannot write (" + ec.message() + ")");
  }
}

Image read_png(const std::filesystem::path& path) {
  std::FILE* file = std::fopen(path.c_str(), "rb");
  if (file == nullptr) {
    throw Error(ErrorCode::kIo, path.string() + ": cannot open (" + std::strerror(errno) + ")");
  }
  unsigned char signature[8] = {};
  const bool is_png = std::fread(signature, 1, 8, file) == 8 && png_sig_cmp(signature, 0, 8) == 0;
  if (!is_png) {
    std::fclose(file);
    throw Error(ErrorCode::kParse, path.string() + ": byte 0: not a PNG file");
  }
  std::rewind(file);
  Image image;
  PngErrorSink sink;
  const bool ok = read_png_file(file, &image, &sink);
  std::fclose(file);
  if (!ok) throw Error(ErrorCode::kParse, path.string() + ": bad PNG (" + sink.message + ")");
  return image;
}

}  // namespace tessera
