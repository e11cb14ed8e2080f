/* A small JSON reader for the test vectors: objects, arrays, strings, numbers, true/false/null. */
#ifndef MINIJSON_H
#define MINIJSON_H

#include <stddef.h>

typedef enum { JSON_NULL, JSON_BOOL, JSON_NUMBER, JSON_STRING, JSON_ARRAY, JSON_OBJECT } json_kind;

typedef struct json {
    json_kind kind;
    double number;      /* JSON_NUMBER, JSON_BOOL (0 or 1) */
    char *string;       /* JSON_STRING; the key for members of an object */
    char *key;
    struct json *child; /* first element or member */
    struct json *next;  /* next sibling */
} json;

/* Parses a whole file; NULL (with a message on stderr) if it cannot be read or parsed. */
json *json_load(const char *path);
/* The member named key of an object, or NULL. */
const json *json_get(const json *obj, const char *key);
size_t json_len(const json *arr);

#endif
