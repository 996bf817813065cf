// The declarations of d3flow's one stb_image / stb_image_write build (dataloader/stb.cc): PNG and JPEG decoders
// from memory (no stdio, no HDR / linear float), the JPEG encoder to a callback. Used by dataloader/jpeg.cc (the
// shard codec) and the stb backend of dataloader/image_io.cc. The symbols have hidden visibility: they do not
// leave a shared object built from this library, so no other copy of stb can clash with them.
#pragma once

#define STBI_ONLY_PNG
#define STBI_ONLY_JPEG
#define STBI_NO_STDIO
#define STBI_NO_LINEAR
#define STBI_NO_HDR
#define STBI_MAX_DIMENSIONS (1 << 16)
#define STBIDEF extern __attribute__((visibility("hidden")))
#define STBI_WRITE_NO_STDIO
#define STBIWDEF extern "C" __attribute__((visibility("hidden")))
#include "stb_image.h"
#include "stb_image_write.h"
