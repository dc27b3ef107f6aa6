/*
 * compiler.h - the few compiler-specific annotations the firmware uses.
 */
#ifndef COCONTOUR_COMPILER_H
#define COCONTOUR_COMPILER_H

/* Warn when the result of a fallible call is ignored (nanopb habit). */
#if defined(__GNUC__) || defined(__clang__)
#define COCO_NODISCARD __attribute__((warn_unused_result))
#else
#define COCO_NODISCARD
#endif

/* printf-style format checking: the format is argument fmt, the values from first. */
#if defined(__GNUC__) || defined(__clang__)
#define COCO_PRINTF(fmt, first) __attribute__((format(printf, fmt, first)))
#else
#define COCO_PRINTF(fmt, first)
#endif

#endif /* COCONTOUR_COMPILER_H */
